# One image for every gaitforge service (server, agent workers, trainer); see docker-compose.yml.
FROM python:3.11-slim
# torch's plain PyPI wheel is the CUDA build (gigabytes the simulator never uses): pass the
# index of a CPU torch build with `--build-arg PIP_EXTRA_INDEX_URL=...` (see docs/multi_host.md).
ARG PIP_EXTRA_INDEX_URL=""
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL}
WORKDIR /opt/gaitforge
COPY pyproject.toml README.md ./
COPY server server
COPY agent_client agent_client
COPY nao nao
COPY walk_engine walk_engine
COPY gym_bridge gym_bridge
COPY control_protocol control_protocol
COPY algorithms algorithms
COPY experiments experiments
COPY simwire simwire
COPY viewer viewer
COPY configs configs
COPY scripts scripts
COPY third_party third_party
# gaitforge's build of pybullet (its PyPI source with one patch, compiled: about 10 min;
# scripts/install_pybullet.sh), then the project, whose pybullet==3.2.7 that build satisfies.
RUN apt-get update && apt-get install -y --no-install-recommends g++ patch && rm -rf /var/lib/apt/lists/* \
    && bash scripts/install_pybullet.sh python
RUN pip install -e '.[viewer]'
# 3100 agents, 3200 monitor/trainer (server); 5600 control (agent worker); 8080 browser viewer
EXPOSE 3100 3200 5600 8080
CMD ["python", "-m", "server", "--host", "0.0.0.0"]
