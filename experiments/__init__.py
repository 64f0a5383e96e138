"""gaitforge experiments: the runner around the learners of ``algorithms/``.

Run configs (:mod:`experiments.config`), run folders (:mod:`experiments.run_folder`) and the
command lines that train, evaluate and compare runs:

    python -m experiments.train --config configs/cmaes.toml       # also: gaitforge-train
    python -m experiments.evaluate runs/RUN --distance 15 --trials 100
    python -m experiments.compare runs/A runs/B --out runs/compare
    python -m experiments.reproduce train|figure5|table2 --out runs/reproduce   # the paper's experiments

The learners see only Gymnasium interfaces; this package builds their envs (the gym bridge for
``gaitforge/...`` ids), reads their progress through the ``algorithms.Algorithm`` contract and
knows the robot side (walk tests, traces, videos).
"""
