"""Tune one get-up motion with CMA-ES: the real agent against the server's World, in-process.

The motion is a few phases (keyframes): each a duration and the right side's angles of
:data:`COLUMNS` (the left mirrored), then the walk's stand pose (:data:`STAND_ROW`). A candidate
is scored on ``--starts`` trials of bench/getup.py (``run_trial``: walking, then put down lying
with a random yaw, spot and joint offsets), fresh seeds every generation, so what wins is robust,
not lucky on a few starts:

* stood (torso tilt < 25 deg, z > 0.3 m for 0.5 s within 4 s) and walked on 0.3 m without a fall
  (within 2 s): 2 + 0.25 * (4 s - time) / 4 s;
* stood, then fell: 1.4 (a get-up that ends moving, not balanced, is not enough);
* not stood: the first try's highest torso z / 0.36 m (partial credit, so the search can climb).

CMA-ES works on the offsets from ``--base`` in units of :data:`SCALE` (0.1 s, 20 deg). The
running best and CMA's mean are written to ``--out`` (JSON rows) after every generation; the
tables in agent_client/getup.py are such rows. Check a result with fresh seeds:
``bench/getup.py --seed 7``.

Usage::

    .venv/bin/python bench/tune_getup.py --face down --minutes 25 --out /tmp/front.json
    .venv/bin/python bench/tune_getup.py --face up --base-table --minutes 10 --out /tmp/back.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import cma
import numpy as np
from getup import run_trial  # bench/ is on sys.path when this file runs as a script

from agent_client.getup import GET_UP_TABLES, GET_UP_TABLES_BY_TYPE, Motion, Posture, default_motions, parse_motion
from server.world import World

#: The tuned angles of each phase (right side; the left mirrored).
COLUMNS = ("lj1", "lj2", "lj3", "lj4", "lj5", "lj6", "aj1", "aj2", "aj3", "aj4")
#: The last row of every get-up: into the walk's stand pose in 0.5 s (not tuned).
STAND_ROW = (0.5, 0.0, 0.0, 23.2, -61.8, 38.5, 0.0, -80.0, -15.0, 0.0, 15.0)
#: Search units: s for the durations, deg for the angles.
SCALE = np.array([0.1] + [20.0] * len(COLUMNS))
#: Shortest and longest phase, s.
PHASE_S = (0.02, 0.8)
#: The designed start of the face-down search: the classic Nao front get-up.
FRONT_DESIGN = [
    [0.25, 0, 0, 0, 0, 0, 0, -40, -30, 0, 0],  # arms out to the sides
    [0.30, 0, 0, 20, -40, 0, 0, 10, -10, 0, 0],  # push up on the arms
    [0.30, -60, -30, 100, -130, 40, 35, 30, -10, 0, 0],  # knees under the hips, legs splayed
    [0.30, -60, -60, 100, -130, 40, 35, 60, -10, 0, 0],  # push back onto the feet
    [0.40, 0, -7, 37, -102, 65, -8, -117, -38, 48, -9],  # crouch
]
LIMIT_S = 4.0
#: The walk on that a candidate's stand must survive: m, within s.
WALK_ON_M, WALK_ON_S = 0.3, 2.0


def table_text(rows: np.ndarray | list[list[float]]) -> str:
    """A get-up table (agent_client.getup format) from phase rows plus :data:`STAND_ROW`."""
    lines = ["t_s " + " ".join(COLUMNS)]
    for r in [*list(rows), STAND_ROW]:
        lines.append(" ".join(f"{v:.2f}" if i == 0 else f"{v:.1f}" for i, v in enumerate(r)))
    return "\n".join(lines) + "\n"


def rows_of(x: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Phase rows (n, 1 + len(COLUMNS)) from CMA's offsets ``x`` (n * (1 + len(COLUMNS)),)."""
    rows = base + np.asarray(x).reshape(base.shape) * SCALE
    rows[:, 0] = np.clip(rows[:, 0], *PHASE_S)
    return rows


def posture_of(face: str) -> Posture:
    """The lying posture a ``--face`` names ("down" or "up")."""
    return Posture.FACE_DOWN if face == "down" else Posture.FACE_UP


def score(rows: np.ndarray, face: str, seeds: list[int], world: World, robot_type: int = 0) -> float:
    """Mean trial score (see the module docstring) of one candidate over ``seeds``, for ``robot_type``
    (``world``'s robot must be of that type)."""
    posture = posture_of(face)
    motions: dict[Posture, Motion] = default_motions(robot_type)
    motions[posture] = parse_motion("candidate", table_text(rows), robot_type)
    total = 0.0
    for seed in seeds:
        tr = run_trial(world, robot_type, face, np.random.default_rng(seed), LIMIT_S, WALK_ON_M, WALK_ON_S, motions,
                       first_try_only=True)
        if tr.ok:
            total += 2.0 + 0.25 * (LIMIT_S - tr.stood_s) / LIMIT_S
        elif math.isfinite(tr.stood_s):
            total += 1.4
        else:
            total += min(tr.first_try_height_m, 0.36) / 0.36
    return total / len(seeds)


def base_rows_of_table(face: str, robot_type: int = 0) -> np.ndarray:
    """The table ``robot_type`` plays now, rows before its stand row, in :data:`COLUMNS` order."""
    posture = posture_of(face)
    table = GET_UP_TABLES_BY_TYPE.get(robot_type, {}).get(posture, GET_UP_TABLES[posture])
    lines = [ln.split("#", 1)[0].split() for ln in table.strip().splitlines()]
    header, rows = lines[0][1:], [[float(v) for v in ln] for ln in lines[1:] if ln]
    return np.array([[r[0]] + [r[1 + header.index(c)] if c in header else 0.0 for c in COLUMNS]
                     for r in rows[:-1]])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--face", choices=("down", "up"), required=True)
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0,
                    help="robot type to tune for (default 0)")
    ap.add_argument("--base-table", action="store_true",
                    help="start from the table the type plays now (default: face down starts from FRONT_DESIGN)")
    ap.add_argument("--base-json", type=Path, help="start from the 'mean' rows of an earlier --out file")
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--starts", type=int, default=6, help="trials per candidate (default %(default)s)")
    ap.add_argument("--sigma", type=float, default=1.0, help="initial step, in SCALE units")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.face == "up" and not args.base_table:
        ap.error("--face up has no designed start: use --base-table")
    if args.base_json is not None:
        base = np.array(json.loads(args.base_json.read_text())["mean"], dtype=float)
    elif args.base_table:
        base = base_rows_of_table(args.face, args.robot_type)
    else:
        base = np.array(FRONT_DESIGN, dtype=float)
    es = cma.CMAEvolutionStrategy(np.zeros(base.size), args.sigma,
                                  {"popsize": args.popsize, "seed": args.seed, "verbose": -9})
    best_f, best_rows = -math.inf, base
    start = time.monotonic()
    with World() as world:
        gen = 0
        while time.monotonic() - start < 60.0 * args.minutes and not es.stop():
            gen += 1
            xs = es.ask()
            seeds = [1000 * gen + i for i in range(args.starts)]  # fresh starts every generation
            fits = [score(rows_of(x, base), args.face, seeds, world, args.robot_type) for x in xs]
            es.tell(xs, [-f for f in fits])
            i = int(np.argmax(fits))
            if fits[i] > best_f:
                best_f, best_rows = fits[i], rows_of(xs[i], base)
            print(f"gen {gen} {time.monotonic() - start:.0f} s: best {fits[i]:.3f} median {np.median(fits):.3f}",
                  flush=True)
            args.out.write_text(json.dumps({"best": best_rows.tolist(), "best_score": best_f,
                                            "mean": rows_of(es.mean, base).tolist(), "generations": gen}))
    print(table_text(best_rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
