"""Measure the World's physics: standing stability, foot forces, a squat, CPU per cycle.

Prints measurements only (no pass/fail). Usage::

    .venv/bin/python bench/physics_tuning.py                      # defaults
    .venv/bin/python bench/physics_tuning.py --set substeps=8 --set solver_iterations=30
    .venv/bin/python bench/physics_tuning.py --set solver=pgs --set substeps=4 --set solver_iterations=50 \
        --set motor_position_gain=0.1  # the old iterative setting
    .venv/bin/python bench/physics_tuning.py --only timing --robots 1 4 11

Each ``--set NAME=VALUE`` overrides one ``PhysicsSettings`` field (value parsed as a
Python literal). Numbers in docs/physics.md come from this script.
"""

from __future__ import annotations

import argparse
import ast
import math
import time
from dataclasses import fields

import numpy as np

from nao.model import BEAM_TORSO_HEIGHT_M, ROBOT_TYPES, nao_model
from nao.spatial import tilt_deg
from server.world import PhysicsSettings, World

CYCLES_PER_S = 50


def standing(settings: PhysicsSettings, robot_type: int, seconds: float) -> None:
    """Beam at torso z 0.4 with all joints 0 and command nothing; report the second half."""
    with World(settings) as w:
        rid = w.add_robot(robot_type, (0.0, -1.0, BEAM_TORSO_HEIGHT_M), 0.0)
        n = int(seconds * CYCLES_PER_S)
        fz, fx, gyro, acc = [], [], [], []
        start_xy = None
        for k in range(n):
            w.step()
            if k == n // 2:
                start_xy = w.torso_pose(rid)[0][:2].copy()
            if k >= n // 2:
                s = w.sense(rid)
                fz.append([s.frp[f][1][2] if f in s.frp else 0.0 for f in ("rf", "lf")])
                fx.append([s.frp[f][1][0] if f in s.frp else 0.0 for f in ("rf", "lf")])
                gyro.append(np.abs(s.gyro_dps).max())
                acc.append(s.acc_mps2)
        s = w.sense(rid)
        pos, orn = w.torso_pose(rid)
        fz_a, fx_a = np.asarray(fz), np.asarray(fx)
        joints = np.abs(list(s.joint_deg.values())).max()
        creep_mm = 1000 * np.linalg.norm(pos[:2] - start_xy)
        half = nao_model(robot_type).total_mass_kg * settings.gravity_mps2 / 2
        print(f"type {robot_type} standing {seconds:.0f} s: tilt {tilt_deg(orn):.2f} deg, max |joint| {joints:.2f} deg, "
              f"torso z {pos[2]:.4f} m, creep {creep_mm:.2f} mm over the last half")
        print(f"    FRP z rf/lf mean {fz_a[:, 0].mean():.2f} / {fz_a[:, 1].mean():.2f} N (half weight {half:.2f}), "
              f"std {fz_a[:, 0].std():.2f} / {fz_a[:, 1].std():.2f}; FRP x mean {fx_a[:, 0].mean():.2f} / "
              f"{fx_a[:, 1].mean():.2f} N; toes {sorted(set(s.frp) - {'rf', 'lf'})}")
        print(f"    ACC mean {np.round(np.mean(acc, axis=0), 3)} m/s^2, max |GYR| {max(gyro):.2f} deg/s")


def squat(settings: PhysicsSettings, cycles: int = 150) -> None:
    """Type 0 squats down and up by velocity commands (hip/knee/ankle pitch), like a slow gait."""
    with World(settings) as w:
        rid = w.add_robot(0, (0.0, -1.0, BEAM_TORSO_HEIGHT_M), 0.0)
        for _ in range(25):
            w.step()
        peak_f = 0.0
        min_tilt = 0.0
        for k in range(cycles):
            phase = 2 * math.pi * k / cycles
            v = 0.75 * math.sin(phase)  # rad/s; knee to -0.75 * 3 s / pi = -41 deg and back
            for s_ in "rl":
                w.set_joint_velocity(rid, f"{s_}le3", v / 2)
                w.set_joint_velocity(rid, f"{s_}le4", -v)
                w.set_joint_velocity(rid, f"{s_}le5", v / 2)
            w.step()
            s = w.sense(rid)
            peak_f = max([peak_f] + [f[2] for _, f in s.frp.values()])
            min_tilt = max(min_tilt, tilt_deg(w.torso_pose(rid)[1]))
            if k % 25 == 0:
                com = w.center_of_mass(rid)
                feet = (w.body_pose(rid, "rfoot")[0] + w.body_pose(rid, "lfoot")[0]) / 2
                print(f"    cycle {k}: knee {s.joint_deg['rlj4']:.1f} deg, tilt {tilt_deg(w.torso_pose(rid)[1]):.2f} deg, "
                      f"COM - feet centre (x, y) {np.round(1000 * (com - feet)[:2], 1)} mm")
        s = w.sense(rid)
        print(f"squat {cycles} cycles: max tilt {min_tilt:.2f} deg, peak foot force {peak_f:.1f} N, "
              f"end knees {s.joint_deg['rlj4']:.1f}/{s.joint_deg['llj4']:.1f} deg")


def _ramp(w: World, rid: int, start: dict[str, float], end: dict[str, float], cycles: int) -> None:
    """Drive joints from ``start`` to ``end`` (degrees) along a straight line by velocity commands."""
    for k in range(cycles):
        a = (k + 1) / cycles
        q = w.sense(rid).joint_deg
        for name, goal in end.items():
            target = start.get(name, 0.0) * (1 - a) + goal * a
            w.set_joint_velocity(rid, name.replace("j", "e", 1), math.radians(target - q[name]) / 0.02 * 0.5)
        w.step()


def one_leg(settings: PhysicsSettings, hold_cycles: int = 250) -> None:
    """Type 0 shifts its weight onto the right foot, lifts the left one and holds (single support)."""
    with World(settings) as w:
        rid = w.add_robot(0, (0.0, -1.0, BEAM_TORSO_HEIGHT_M), 0.0)
        for _ in range(25):
            w.step()
        shift = {"rlj2": 14.0, "llj2": 14.0, "rlj6": -14.0, "llj6": -14.0}
        _ramp(w, rid, {}, shift, 100)
        lift = dict(shift, llj3=30.0, llj4=-60.0, llj5=30.0)
        _ramp(w, rid, shift, lift, 100)
        foot0 = w.body_pose(rid, "rfoot")[0]
        _ramp(w, rid, lift, lift, hold_cycles)
        s = w.sense(rid)
        creep_mm = 1000 * np.linalg.norm(w.body_pose(rid, "rfoot")[0] - foot0)
        frp = {k: np.round(f, 2).tolist() for k, (_, f) in s.frp.items()}
        print(f"one leg {hold_cycles} cycles: FRP {frp} (weight {nao_model(0).total_mass_kg * 9.81:.2f} N), "
              f"tilt {tilt_deg(w.torso_pose(rid)[1]):.2f} deg, stance foot moved {creep_mm:.3f} mm, "
              f"lifted foot z {w.body_pose(rid, 'lfoot')[0][2]:.3f} m")


def flail(settings: PhysicsSettings, robot_type: int, cycles: int = 150) -> None:
    """Random joint velocities (falls, limbs hitting the ground): how far joints overshoot their stops."""
    with World(settings) as w:
        rid = w.add_robot(robot_type, (0.0, -1.0, BEAM_TORSO_HEIGHT_M), 0.0)
        rng = np.random.default_rng(robot_type)
        model = w.robot_model(rid)
        worst_deg, worst_joint, over_cycles = 0.0, "", 0
        for k in range(cycles):
            if k % 5 == 0:
                for e in model.effector_names:
                    w.set_joint_velocity(rid, e, rng.uniform(-7.0, 7.0))
            w.step()
            s = w.sense(rid)
            over = [(max(j.min_deg - s.joint_deg[j.perceptor], s.joint_deg[j.perceptor] - j.max_deg), j.perceptor)
                    for j in model.joints]
            o, name = max(over)
            over_cycles += o > 1.0
            if o > worst_deg:
                worst_deg, worst_joint = o, name
        print(f"type {robot_type} flailing {cycles} cycles: worst stop overshoot {worst_deg:.2f} deg ({worst_joint}), "
              f"cycles with any joint > 1 deg past its stop: {over_cycles}")


def timing(settings: PhysicsSettings, counts: list[int], cycles: int, repeats: int = 3) -> None:
    """CPU ms per cycle (step + sense of every robot), robots standing 1 m apart; best of ``repeats``."""
    for n in counts:
        with World(settings) as w:
            ids = [w.add_robot(0, (-5.0 + 1.0 * i, -1.0, BEAM_TORSO_HEIGHT_M), 0.0) for i in range(n)]
            for _ in range(20):
                w.step()
            best_ms, best_sense_ms = math.inf, math.inf
            for _ in range(repeats):
                t0 = time.process_time()
                for _ in range(cycles):
                    w.step()
                    for rid in ids:
                        w.sense(rid)
                best_ms = min(best_ms, (time.process_time() - t0) * 1000 / cycles)
                t0 = time.process_time()
                for _ in range(cycles):
                    for rid in ids:
                        w.sense(rid)
                best_sense_ms = min(best_sense_ms, (time.process_time() - t0) * 1000 / cycles)
        print(f"{n:2d} robots: {best_ms:.2f} ms CPU per cycle (step + sense), of which sense {best_sense_ms:.2f} ms "
              f"(best of {repeats} x {cycles} cycles)")


def _settings(overrides: list[str]) -> PhysicsSettings:
    names = {f.name for f in fields(PhysicsSettings)}
    kw = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in names:
            raise SystemExit(f"unknown setting {name!r}; one of {sorted(names)}")
        try:
            kw[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):  # a bare word, e.g. solver=pgs
            kw[name] = value
    return PhysicsSettings(**kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a PhysicsSettings field")
    ap.add_argument("--only", choices=["standing", "squat", "one_leg", "flail", "timing"], help="run one part")
    ap.add_argument("--seconds", type=float, default=10.0, help="standing duration, s")
    ap.add_argument("--types", type=int, nargs="*", default=list(ROBOT_TYPES))
    ap.add_argument("--robots", type=int, nargs="*", default=[1, 4, 11])
    ap.add_argument("--cycles", type=int, default=200, help="timed cycles")
    args = ap.parse_args()
    settings = _settings(args.set)
    print(settings)
    if args.only in (None, "standing"):
        for t in args.types:
            standing(settings, t, args.seconds)
    if args.only in (None, "squat"):
        squat(settings)
    if args.only in (None, "one_leg"):
        one_leg(settings)
    if args.only in (None, "flail"):
        for t in args.types:
            flail(settings, t)
    if args.only in (None, "timing"):
        timing(settings, args.robots, args.cycles)


if __name__ == "__main__":
    main()
