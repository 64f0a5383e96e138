"""Issue 11's straight walk on the agent's own senses, and its localization error, per robot type.

For each type: ``--trials`` straight walks of ``--distance`` m (agent_client.walk_test, its own server
with ``--ground-truth`` and SimSpark's seeded beam noise), steered by the agent's vision localization
(never by ground truth); ground truth only measures. Prints per type: speed (avg/min over the trials
that reached), largest lateral drift, falls, and the localization error (torso x-y, estimate vs the GT
perceptor, every cycle of every trial: median and 95th percentile). ``--circle`` adds, per type, one
walk on a constant turn command (``--circle-turn``) for ``--circle-s`` simulated seconds with no
steering: the camera sweeps past views with few or no flags, which the straight walk never shows.
Measures only; not part of ``make test``::

    .venv/bin/python bench/localization_walk.py --types 0,1,2,3,4 --trials 20 [--circle] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent_client.walk_test import TrialResult, WalkTestConfig, run_walk_test


def _loc(trials: list[TrialResult]) -> dict[str, float | None]:
    errors = [e for t in trials for e in t.loc_errors_m]
    if not errors:
        return {"median_m": None, "p95_m": None, "max_m": None, "samples": 0}
    median, p95 = (float(v) for v in np.percentile(errors, [50, 95]))
    return {"median_m": median, "p95_m": p95, "max_m": float(max(errors)), "samples": len(errors)}


def straight(robot_type: int, trials: int, distance_m: float, seed: int) -> dict[str, Any]:
    cfg = WalkTestConfig(robot_type=robot_type, distance_m=distance_m, trials=trials, seed=seed,
                         timeout_s=max(60.0, 8.0 * distance_m))
    done, summary = run_walk_test(cfg)
    speeds = [t.speed_mps for t in done if t.speed_mps is not None]
    return {
        "type": robot_type, "trials": len(done), "reached": summary["reached"], "falls": summary["falls"],
        "speed_avg_mps": float(np.mean(speeds)) if speeds else None,
        "speed_min_mps": min(speeds) if speeds else None,
        "max_drift_m": summary["max_drift_m"],
        "steered_by": done[0].steering_source if done else None, "measured_by": done[0].position_source if done else None,
        "localization": _loc(done),
    }


def circle(robot_type: int, forward: float, turn: float, duration_s: float, seed: int) -> dict[str, Any]:
    cfg = WalkTestConfig(robot_type=robot_type, distance_m=100.0, trials=1, seed=seed, timeout_s=duration_s,
                         start_xy_m=(-5.0, 0.0), command=(forward, 0.0, turn), heading_hold_gain=0.0)
    done, _ = run_walk_test(cfg)
    return {"type": robot_type, "forward": forward, "turn": turn, "seconds": duration_s, "fell": bool(done and done[0].fell),
            "localization": _loc(done)}


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--types", default="0,1,2,3,4", help="comma-separated robot types (default %(default)s)")
    ap.add_argument("--trials", type=int, default=20, help="straight walks per type (default %(default)s)")
    ap.add_argument("--distance", type=float, default=15.0, help="metres per walk (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="server seed: the beam noise (default %(default)s)")
    ap.add_argument("--circle", action="store_true", help="also one turning walk per type (localization only)")
    ap.add_argument("--circle-forward", type=float, default=0.6,
                    help="forward command of --circle (default %(default)s)")
    ap.add_argument("--circle-turn", type=float, default=0.2, help="turn command of --circle (default %(default)s)")
    ap.add_argument("--circle-s", type=float, default=30.0, help="simulated seconds of --circle (default %(default)s)")
    ap.add_argument("--json", metavar="PATH", default=None, help="write the rows as JSON")
    opts = ap.parse_args()
    types = [int(t) for t in opts.types.split(",") if t.strip()]
    rows: dict[str, list[dict[str, Any]]] = {"straight": [], "circle": []}
    print(f"straight walk {opts.distance:g} m x {opts.trials} trials, beam noise, seed {opts.seed}; "
          "steered by the agent's estimate, measured by GT")
    print(f"{'type':>4} {'reached':>7} {'falls':>5} {'speed_avg':>9} {'speed_min':>9} {'drift_max':>9} "
          f"{'loc_med_m':>9} {'loc_p95_m':>9} {'loc_max_m':>9}  wall_s")
    for robot_type in types:
        t0 = time.monotonic()
        r = straight(robot_type, opts.trials, opts.distance, opts.seed)
        rows["straight"].append(r)
        loc = r["localization"]
        print(f"{robot_type:>4} {r['reached']:>4}/{r['trials']:<2} {r['falls']:>5} {_fmt(r['speed_avg_mps']):>9} "
              f"{_fmt(r['speed_min_mps']):>9} {_fmt(r['max_drift_m']):>9} {_fmt(loc['median_m']):>9} "
              f"{_fmt(loc['p95_m']):>9} {_fmt(loc['max_m']):>9}  {time.monotonic() - t0:.0f}", flush=True)
    if opts.circle:
        print(f"\nturning walk: command ({opts.circle_forward:g}, 0, {opts.circle_turn:g}) for {opts.circle_s:g} s "
              "from (-5, 0), no steering")
        print(f"{'type':>4} {'fell':>5} {'loc_med_m':>9} {'loc_p95_m':>9} {'loc_max_m':>9} {'samples':>7}")
        for robot_type in types:
            c = circle(robot_type, opts.circle_forward, opts.circle_turn, opts.circle_s, opts.seed)
            rows["circle"].append(c)
            loc = c["localization"]
            print(f"{robot_type:>4} {str(c['fell']):>5} {_fmt(loc['median_m']):>9} {_fmt(loc['p95_m']):>9} "
                  f"{_fmt(loc['max_m']):>9} {loc['samples']:>7}", flush=True)
    if opts.json:
        Path(opts.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
