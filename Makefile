# gaitforge developer commands. `make test` is what CI runs (.ci/run).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test test-fast lint typecheck install clean bench server demo

# Create the virtual environment when missing and (re)install the project when
# pyproject.toml or the pybullet build changed since the last install. pybullet is gaitforge's
# build of 3.2.7 (scripts/install_pybullet.sh: its friction cap raised for the simspark preset;
# compiled once, about 10 min, then cached), which satisfies pyproject's pybullet==3.2.7.
$(STAMP): pyproject.toml scripts/install_pybullet.sh third_party/pybullet-3.2.7-gaitforge.patch
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	bash scripts/install_pybullet.sh $(PY)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# Lint and types first (seconds), then the whole suite.
test: $(STAMP) lint typecheck
	$(PY) -m pytest -q

# The tests marked `fast` (pyproject.toml markers): no server or worker process, under a minute.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m fast

# ruff (rules in pyproject.toml [tool.ruff]) over the whole tree: packages, tests, bench, scripts.
lint: $(STAMP)
	$(VENV)/bin/ruff check .

# mypy over the packages (pyproject.toml [tool.mypy]).
typecheck: $(STAMP)
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) bench/server_throughput.py

server: $(STAMP)
	$(PY) -m server

# Optimize the walk with CMA-ES (~5 min on 2 cores), then the 15 m test of best vs default.
# More options: make demo DEMO_ARGS="--budget 300 --trials 20"
demo: $(STAMP)
	$(PY) scripts/demo.py $(DEMO_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
