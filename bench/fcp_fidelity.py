"""FC Portugal's own probes against gaitforge and (optionally) the reference rcssserver3d.

Runs FC Portugal's agent (FCPCodebase: its world model, its pretrained Walk, its Get_Up and
Fall poses, unmodified) against a gaitforge server and, with ``--reference CMD``, against a
reference rcssserver3d, and prints one table with both numbers per row. Measures only; it
asserts nothing. Not part of ``make test`` (CI has no FCP)::

    .venv/bin/python bench/fcp_fidelity.py --fcp /work/ref/fcp --fcp-python /work/ref/fcp-venv/bin/python \\
        --reference '/work/ref/run_rcssserver3d.sh {agent_port} {monitor_port}'

Probes (a fresh server for every run, so nothing - team side, robots, clock - carries over):

1. ``rest``: type 0, officially beamed to (-3, 0), then zero joint-speed commands for
   ``--rest-seconds`` (3 s): max |HJ angle|, ACC, GYR (FCP's frame: x forward, y left, z up) and
   the FRP force z of rf / lf at the end.
2. ``walk``: per robot type, FCP's Basic_Run reset (beamed floating at (-14, 0, 0.5) with
   Zero_Bent_Knees for 25 cycles, beamed onto the ground, 1 s of Zero_Bent_Knees), then FCP's
   Walk skill for ``--walk-seconds`` (10 s) toward the absolute point 26 m ahead. Distance covered
   along x, |dy| at the end and at most, fell (head below 0.3 m or FCP's Get_Up.is_ready()).
3. ``getup``: FCP's scripts/utils/Get_Up.py loop (type ``--getup-type``, 0): officially beamed
   to (-3, 0), 1 s of Zero_Bent_Knees, then per fall: Fall_Front, Fall_Back, Fall_Left,
   Fall_Right, then random joint speeds (seeded), each until FCP thinks it is down (its loc_head_z
   < 0.3 or torso inclination > 50 deg), then FCP's Get_Up skill and Zero_Bent_Knees (as
   execute_to_completion, with caps). Recovered = Get_Up finished and the ground-truth head stays
   at or above 0.4 m during ``--hold-seconds`` (1 s) of Zero_Bent_Knees; the time is Get_Up's
   duration. A robot that did not recover is beamed upright again before the next fall (FCP's
   test would go on from the floor), so every fall starts standing.

Positions are the server's ground truth: See's ``mypos`` (FCP's ``cheat_abs_pos``, the head),
on in both servers. The Walk itself steers by FCP's own localization (as in a game); its mean
error against ``mypos`` is printed too. Times are simulated (cycles x 20 ms).

This one file is also the FCP-side driver: run with FCP's python, cwd FCP's root, as
``fcp_fidelity.py --driver PROBE ...`` (the bench does that itself).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULT_TAG = "FCPFID_RESULT "
CYCLE_S = 0.02


# ----------------------------------------------------------------------------- FCP-side driver
# Runs inside FCP's venv with cwd = FCP's root. Imports FCP lazily.


def _driver(args: argparse.Namespace) -> None:
    import numpy as np

    sys.path.insert(0, os.getcwd())
    from agent.Base_Agent import Base_Agent

    np.random.seed(args.seed)
    res: dict = {"probe": args.driver, "type": args.type}
    try:
        agent = Base_Agent(args.host, args.port, args.mport, 1, args.type, "FCPFid",
                           False, False)  # enable_log, enable_draw
        w, r = agent.world, agent.world.robot
        res["side_left"] = bool(w.team_side_is_left)

        def sync() -> None:
            agent.scom.commit_and_send(r.get_command())
            agent.scom.receive()

        if args.driver == "rest":
            res.update(_drive_rest(args, agent, sync))
        elif args.driver == "walk":
            res.update(_drive_walk(args, agent, sync))
        elif args.driver == "getup":
            res.update(_drive_getup(args, agent, sync))
        else:
            raise ValueError(args.driver)
    except BaseException as exc:
        res["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
    print(RESULT_TAG + json.dumps(res), flush=True)
    sys.stdout.flush()
    os._exit(0)


def _drive_rest(args, agent, sync) -> dict:
    import numpy as np

    r = agent.world.robot
    agent.scom.commit_beam((-3, 0), 0)
    n = round(args.rest_seconds / CYCLE_S)
    fz = {"rf": [], "lf": []}
    for i in range(n):
        r.joints_target_speed[:] = 0  # zero commands on every joint
        sync()
        if i >= n - 50:  # last second
            for foot in fz:
                f = r.frp.get(foot)
                fz[foot].append(None if f is None else float(f[5]))
    last = {k: v[-1] for k, v in fz.items()}
    return {
        "seconds": n * CYCLE_S,
        "max_abs_joint_deg": float(np.max(np.abs(r.joints_position))),
        "acc": [float(x) for x in r.acc],
        "gyr": [float(x) for x in r.gyro],
        "frp_z": last,
        "frp_z_range_last_1s": {k: ([min(x for x in v if x is not None), max(x for x in v if x is not None)]
                                    if any(x is not None for x in v) else None) for k, v in fz.items()},
        "head_z_gt": float(r.cheat_abs_pos[2]),
    }


def _drive_walk(args, agent, sync) -> dict:
    import numpy as np

    w, r, b = agent.world, agent.world.robot, agent.behavior
    # FCP's Basic_Run gym reset
    for _ in range(25):
        agent.scom.unofficial_beam((-14, 0, 0.50), 0)
        b.execute("Zero_Bent_Knees")
        sync()
    agent.scom.unofficial_beam((-14, 0, r.beam_height), 0)
    r.joints_target_speed[0] = 0.01  # FCP: move the head to trigger a physics update
    sync()
    for _ in range(round(args.settle_seconds / CYCLE_S)):
        b.execute("Zero_Bent_Knees")
        sync()
    x0, y0, z0 = (float(v) for v in r.cheat_abs_pos)
    target = np.array([x0 + 26.0, y0])
    n = round(args.walk_seconds / CYCLE_S)
    fell_at = None
    max_dy = 0.0
    loc_err = []
    for i in range(n):
        b.execute("Walk", target, True, None, True, None)
        sync()
        x, y, z = r.cheat_abs_pos
        max_dy = max(max_dy, abs(float(y) - y0))
        if fell_at is None and (z < 0.3 or b.is_ready("Get_Up")):
            fell_at = (i + 1) * CYCLE_S
        if w.vision_is_up_to_date and r.loc_is_up_to_date:
            loc_err.append(float(np.linalg.norm(r.loc_head_position[:2] - r.cheat_abs_pos[:2])))
    x, y, z = (float(v) for v in r.cheat_abs_pos)
    return {
        "seconds": n * CYCLE_S, "start": [x0, y0, z0], "end": [x, y, z],
        "distance_m": x - x0, "dy_end_m": abs(y - y0), "dy_max_m": max_dy,
        "fell": fell_at is not None, "fell_at_s": fell_at,
        "loc_err_mean_m": (sum(loc_err) / len(loc_err)) if loc_err else None,
        "loc_updates": len(loc_err),
    }


def _drive_getup(args, agent, sync) -> dict:
    import numpy as np

    _w, r, b = agent.world, agent.world.robot, agent.behavior
    gu = b.get_custom_behavior_object("Get_Up")
    def beam_and_settle() -> None:
        agent.scom.commit_beam((-3, 0), 0)
        for _ in range(round(args.settle_seconds / CYCLE_S)):
            b.execute("Zero_Bent_Knees")
            sync()

    def fcp_down() -> bool:  # the condition of FCP's Get_Up test loop
        return not (r.loc_head_z > 0.3 and r.imu_torso_inclination < 50)

    beam_and_settle()
    fall_cap = round(args.fall_cap_seconds / CYCLE_S)
    getup_cap = round(args.getup_cap_seconds / CYCLE_S)
    falls = []
    for i in range(args.falls):
        kind = ["Fall_Front", "Fall_Back", "Fall_Left", "Fall_Right"][i % 4] if i < 4 else "random"
        rnd = np.random.uniform(-6, 6, r.no_of_joints)
        # FCP's test falls again straight from the last get-up; after a failed one the robot is
        # beamed upright and settles, so that every fall starts standing
        rebeamed = fcp_down() or float(r.cheat_abs_pos[2]) < 0.40
        if rebeamed:
            beam_and_settle()
        started_down = fcp_down()
        k = 0
        while not fcp_down() and k < fall_cap:
            if i < 4:
                b.execute(kind)
            else:
                r.joints_target_speed[:] = rnd
            sync()
            k += 1
        down = fcp_down()
        # Get_Up, as Behavior.execute_to_completion (a custom behavior: the finishing call sends nothing)
        states, flips, prev, n = set(), 0, None, 0
        finished = False
        while n < getup_cap:
            if b.execute("Get_Up"):
                finished = True
                break
            st = getattr(gu, "state", None)
            states.add(st)
            if st == 3 and prev != 3:
                flips += 1
            prev = st
            sync()
            n += 1
        r.joints_target_speed = np.zeros_like(r.joints_target_speed)
        m = 0
        while m < 100 and not b.execute("Zero_Bent_Knees"):
            sync()
            m += 1
        head = float(r.cheat_abs_pos[2])
        for _ in range(round(args.hold_seconds / CYCLE_S)):  # hold, judged on ground truth
            b.execute("Zero_Bent_Knees")
            sync()
            head = min(head, float(r.cheat_abs_pos[2]))
        up = finished and head >= 0.40 and not b.is_ready("Get_Up")
        used = {1: "front", 2: "back"}.get(getattr(gu, "state", None), "?")
        falls.append({
            "fall": kind, "rebeamed": rebeamed, "fall_cycles": k, "down": down, "started_down": started_down,
            "getup_finished": finished, "getup_s": n * CYCLE_S,
            "getup_via": used if finished else None, "flips": flips,
            "head_z_min_after": head, "recovered": up,
        })
    return {"falls": falls}


# ----------------------------------------------------------------------------- orchestration


def _free_port(avoid: set[int]) -> int:
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("0.0.0.0", 0))
            p = s.getsockname()[1]
        if p not in avoid:
            avoid.add(p)
            return p


def _listening(port: int) -> bool:
    """True if something LISTENs on TCP port (read from /proc: no connection is made)."""
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(name) as f:
                next(f)
                for line in f:
                    parts = line.split()
                    if parts[3] == "0A" and int(parts[1].rsplit(":", 1)[1], 16) == port:
                        return True
        except OSError:
            continue
    return False


class Proc:
    """A child in its own session, so that stopping it stops everything it started."""

    live: list[Proc] = []

    def __init__(self, argv: list[str], log: Path, cwd: Path | None = None, env: dict | None = None,
                 sigkill_only: bool = False) -> None:
        self.log_path = log
        self.log = open(log, "wb")
        self.sigkill_only = sigkill_only
        self.p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT,
                                  cwd=cwd, env=env, start_new_session=True)
        Proc.live.append(self)

    def stop(self) -> None:
        if self.p.poll() is None:
            try:
                if not self.sigkill_only:
                    os.killpg(self.p.pid, signal.SIGTERM)
                    try:
                        self.p.wait(5)
                    except subprocess.TimeoutExpired:
                        pass
                os.killpg(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        else:  # the leader is gone; its group may not be
            try:
                os.killpg(self.p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            pass
        self.log.close()
        if self in Proc.live:
            Proc.live.remove(self)

    @classmethod
    def stop_all(cls) -> None:
        for p in list(cls.live):
            p.stop()


def _start_server(kind: str, template: str, logdir: Path, tag: str, startup_s: float) -> tuple[Proc, int, int]:
    used: set[int] = set()
    ap, mp = _free_port(used), _free_port(used)
    cmd = template.format(agent_port=ap, monitor_port=mp)
    env = dict(os.environ)
    if kind == "gaitforge":
        env["GAITFORGE_SERVER_PROFILE"] = "rcssserver3d"
    argv = shlex.split(cmd)
    proc = Proc(argv, logdir / f"{tag}-{kind}-server.log", cwd=REPO if kind == "gaitforge" else None,
                env=env, sigkill_only=(kind == "reference"))
    t0 = time.monotonic()
    while not (_listening(ap) and _listening(mp)):
        if proc.p.poll() is not None:
            proc.stop()
            raise RuntimeError(f"{kind} server exited (rc {proc.p.returncode}) before listening; "
                               f"see {proc.log_path}")
        if time.monotonic() - t0 > startup_s:
            proc.stop()
            raise RuntimeError(f"{kind} server not listening on {ap}/{mp} after {startup_s} s; see {proc.log_path}")
        time.sleep(0.1)
    time.sleep(0.3)
    return proc, ap, mp


def _run_driver(opts, probe: str, kind: str, rtype: int, logdir: Path) -> dict:
    tag = f"{probe}-t{rtype}"
    t0 = time.monotonic()
    template = opts.reference if kind == "reference" else opts.gaitforge
    try:
        server, ap, mp = _start_server(kind, template, logdir, tag, opts.startup_timeout)
    except RuntimeError as exc:
        return {"error": str(exc), "wall_s": time.monotonic() - t0}
    try:
        argv = [opts.fcp_python, str(Path(__file__).resolve()), "--driver", probe,
                "--host", "127.0.0.1", "--port", str(ap), "--mport", str(mp), "--type", str(rtype),
                "--seed", str(opts.seed), "--falls", str(opts.falls),
                "--rest-seconds", str(opts.rest_seconds), "--walk-seconds", str(opts.walk_seconds),
                "--settle-seconds", str(opts.settle_seconds), "--fall-cap-seconds", str(opts.fall_cap_seconds),
                "--hold-seconds", str(opts.hold_seconds),
                "--getup-cap-seconds", str(opts.getup_cap_seconds)]
        env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        log = logdir / f"{tag}-{kind}-fcp.log"
        drv = Proc(argv, log, cwd=Path(opts.fcp), env=env)
        try:
            drv.p.wait(opts.driver_timeout)
        except subprocess.TimeoutExpired:
            drv.stop()
            return {"error": f"FCP driver timed out after {opts.driver_timeout} s; see {log}",
                    "wall_s": time.monotonic() - t0}
        drv.stop()
        res = None
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith(RESULT_TAG):
                res = json.loads(line[len(RESULT_TAG):])
        if res is None:
            res = {"error": f"FCP driver gave no result (rc {drv.p.returncode}); see {log}"}
        if server.p.poll() is not None:
            res.setdefault("warning", f"{kind} server exited early (rc {server.p.returncode})")
    finally:
        server.stop()
    res["wall_s"] = time.monotonic() - t0
    return res


# ----------------------------------------------------------------------------- table


def _f(v, fmt="{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def _vec(v) -> str:
    return "-" if v is None else "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def _rows_rest(res: dict) -> list[tuple[str, str]]:
    if "error" in res:
        return [("error", res["error"].splitlines()[0])]
    fz = res["frp_z"]
    rng = res["frp_z_range_last_1s"]
    spread = ""
    for k in ("rf", "lf"):
        if rng.get(k) and rng[k][1] - rng[k][0] > 0.01:
            spread += f" {k} {rng[k][0]:.2f}..{rng[k][1]:.2f}"
    return [
        ("max |HJ angle| (deg)", _f(res["max_abs_joint_deg"])),
        ("ACC x/y/z (m/s2)", _vec(res["acc"])),
        ("GYR x/y/z (deg/s)", _vec(res["gyr"])),
        ("FRP z rf / lf (N)", f"{_f(fz.get('rf'))} / {_f(fz.get('lf'))}"),
        ("FRP z range, last 1 s (N)", spread.strip() or "steady (<0.01)"),
        ("head z, ground truth (m)", _f(res["head_z_gt"])),
    ]


def _rows_walk(res: dict) -> list[tuple[str, str]]:
    if "error" in res:
        return [("error", res["error"].splitlines()[0])]
    fell = "yes at {:.2f} s".format(res["fell_at_s"]) if res["fell"] else "no"
    return [
        ("distance along x (m)", _f(res["distance_m"], "{:.2f}")),
        ("|dy| end / max (m)", f"{res['dy_end_m']:.2f} / {res['dy_max_m']:.2f}"),
        ("fell", fell),
        ("FCP loc. error mean (m)", _f(res["loc_err_mean_m"], "{:.3f}")),
    ]


def _rows_getup(res: dict) -> list[tuple[str, str]]:
    if "error" in res:
        return [("error", res["error"].splitlines()[0])]
    falls = res["falls"]
    ok = [f for f in falls if f["recovered"]]
    times = [f["getup_s"] for f in ok]
    rows = [("recovered", f"{len(ok)}/{len(falls)}"),
            ("Get_Up time, recovered (s)", f"{min(times):.2f}-{max(times):.2f}" if times else "-")]
    for j, f in enumerate(falls, 1):
        if not f["down"] and not f["started_down"]:
            what = f"did not fall in {f['fall_cycles'] * CYCLE_S:.1f} s"
        elif f["recovered"]:
            what = f"up in {f['getup_s']:.2f} s ({f['getup_via']}" + (f", {f['flips']} flip)" if f["flips"] else ")")
        elif f["getup_finished"]:
            what = (f"Get_Up done in {f['getup_s']:.2f} s ({f['getup_via']}), "
                    f"head down to {f['head_z_min_after']:.2f} m: not up")
        else:
            what = f"not up after {f['getup_s']:.1f} s ({f['flips']} flips), head {f['head_z_min_after']:.2f} m"
        if f["started_down"]:
            what = "started down; " + what
        if f["rebeamed"]:
            what = "re-beamed; " + what
        rows.append((f"fall {j} ({f['fall']})", what))
    return rows


def _print_table(title: str, results: dict, kinds: list[str], row_fn) -> None:
    rows = {k: row_fn(results[k]) for k in kinds}
    labels = []
    for k in kinds:
        for lab, _ in rows[k]:
            if lab not in labels:
                labels.append(lab)
    vals = {k: dict(rows[k]) for k in kinds}
    w0 = max([len(title)] + [len(lab) for lab in labels]) + 2
    ws = [max([len(k)] + [len(vals[k].get(lab, "")) for lab in labels]) + 2 for k in kinds]
    print(f"{title:<{w0}}" + "".join(f"{k:<{w}}" for k, w in zip(kinds, ws)))
    for lab in labels:
        print(f"  {lab:<{w0 - 2}}" + "".join(f"{vals[k].get(lab, ''):<{w}}" for k, w in zip(kinds, ws)))


def _main(opts) -> int:
    if not (Path(opts.fcp) / "agent" / "Base_Agent.py").is_file():
        raise SystemExit(f"--fcp {opts.fcp}: not an FCPCodebase root (no agent/Base_Agent.py)")
    if not os.access(opts.fcp_python, os.X_OK):
        raise SystemExit(f"--fcp-python {opts.fcp_python}: not an executable")
    kinds = ["gaitforge"] + (["reference"] if opts.reference else [])
    probes = [p.strip() for p in opts.probes.split(",") if p.strip()]
    types = [int(t) for t in opts.types.split(",")]
    logdir = Path(opts.logs or tempfile.mkdtemp(prefix="fcp_fidelity-"))
    logdir.mkdir(parents=True, exist_ok=True)
    plan: list[tuple[str, int]] = []
    for p in probes:
        if p == "rest":
            plan.append(("rest", 0))
        elif p == "walk":
            plan += [("walk", t) for t in types]
        elif p == "getup":
            plan.append(("getup", opts.getup_type))
        else:
            raise SystemExit(f"unknown probe {p!r} (rest, walk, getup)")
    all_res: dict = {}
    t_start = time.monotonic()
    for probe, t in plan:
        for kind in kinds:
            print(f"[fcp_fidelity] {probe} type {t} on {kind} ...", file=sys.stderr, flush=True)
            res = _run_driver(opts, probe, kind, t, logdir)
            all_res.setdefault(f"{probe}:{t}", {})[kind] = res
            if "error" in res:
                print(f"[fcp_fidelity]   error: {res['error'].splitlines()[0]}", file=sys.stderr, flush=True)
            elif res.get("side_left") is False:
                print("[fcp_fidelity]   warning: the team came up on the right side", file=sys.stderr)
    total = time.monotonic() - t_start

    print()
    print("FC Portugal probes (FCPCodebase, unmodified skills), sync mode, no real time")
    print(f"  gaitforge: {opts.gaitforge}")
    print(f"  reference: {opts.reference or '(not run)'}")
    print("  positions: server ground truth (See mypos = FCP cheat_abs_pos, head); the Walk steers by FCP's own")
    print("  localization; ACC/GYR in FCP's frame (x fwd, y left, z up); times simulated (cycles x 20 ms)")
    print()
    for probe, t in plan:
        r = all_res[f"{probe}:{t}"]
        if probe == "rest":
            _print_table(f"rest, type 0, {opts.rest_seconds:g} s after the beam, zero commands", r, kinds, _rows_rest)
        elif probe == "walk":
            _print_table(f"walk, type {t}, FCP Walk {opts.walk_seconds:g} s toward +26 m", r, kinds, _rows_walk)
        else:
            _print_table(f"getup, type {t}, {opts.falls} falls (FCP Get_Up test)", r, kinds, _rows_getup)
        print()
    if "walk" in probes:
        summary = {k: [] for k in kinds}
        for t in types:
            for k in kinds:
                res = all_res[f"walk:{t}"][k]
                summary[k].append("err" if "error" in res else
                                  f"{res['distance_m']:.2f}" + ("F" if res["fell"] else ""))
        print("walk distance (m) per type " + ",".join(map(str, types)) + " (F = fell):")
        for k in kinds:
            print(f"  {k:<10} " + " / ".join(summary[k]))
        print()
    print(f"wall time {total:.0f} s; logs in {logdir}")
    if opts.json:
        Path(opts.json).write_text(json.dumps({"results": all_res, "wall_s": total,
                                               "gaitforge": opts.gaitforge, "reference": opts.reference},
                                              indent=2))
        print(f"json: {opts.json}")
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    gf_py = REPO / ".venv" / "bin" / "python"
    gf_py = str(gf_py) if gf_py.exists() else sys.executable
    ap.add_argument("--fcp", default="/work/ref/fcp", help="FCPCodebase root (cwd of the agent)")
    ap.add_argument("--fcp-python", default="/work/ref/fcp-venv/bin/python", help="FCP's venv python")
    ap.add_argument("--reference", default=None, metavar="CMD",
                    help="reference server command with {agent_port} {monitor_port}; SIGKILLed when done")
    ap.add_argument("--gaitforge", metavar="CMD",
                    default=f"{shlex.quote(gf_py)} -m server --profile rcssserver3d "
                            "--agent-port {agent_port} --monitor-port {monitor_port}",
                    help="gaitforge server command (run in the repo root, GAITFORGE_SERVER_PROFILE=rcssserver3d)")
    ap.add_argument("--probes", default="rest,walk,getup", help="comma list of rest, walk, getup")
    ap.add_argument("--types", default="0,1,2,3,4", help="robot types for the walk")
    ap.add_argument("--getup-type", type=int, default=0, help="robot type for the get-up probe")
    ap.add_argument("--falls", type=int, default=5)
    ap.add_argument("--rest-seconds", type=float, default=3.0)
    ap.add_argument("--walk-seconds", type=float, default=10.0)
    ap.add_argument("--settle-seconds", type=float, default=1.0, help="Zero_Bent_Knees after a beam")
    ap.add_argument("--hold-seconds", type=float, default=1.0,
                    help="Zero_Bent_Knees after a get-up; recovered = head >= 0.4 m throughout")
    ap.add_argument("--fall-cap-seconds", type=float, default=5.0)
    ap.add_argument("--getup-cap-seconds", type=float, default=15.0)
    ap.add_argument("--seed", type=int, default=0, help="numpy seed of the random fall")
    ap.add_argument("--startup-timeout", type=float, default=30.0)
    ap.add_argument("--driver-timeout", type=float, default=180.0)
    ap.add_argument("--logs", default=None, help="folder for server/agent logs (default: a temp folder)")
    ap.add_argument("--json", default=None, help="also write all results here")
    # driver mode (internal)
    ap.add_argument("--driver", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--host", default="127.0.0.1", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=3100, help=argparse.SUPPRESS)
    ap.add_argument("--mport", type=int, default=3200, help=argparse.SUPPRESS)
    ap.add_argument("--type", type=int, default=0, help=argparse.SUPPRESS)
    return ap


def main() -> int:
    opts = _parser().parse_args()
    if opts.driver:
        _driver(opts)
        return 0

    from stoppable import run_stoppable  # bench/ is on sys.path when this file runs as a script

    return run_stoppable("fcp_fidelity", lambda: _main(opts), Proc.stop_all)


if __name__ == "__main__":
    sys.exit(main())
