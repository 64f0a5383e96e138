"""FC Portugal's gym training throughput: the reference rcssserver3d against gaitforge as ``rcssserver3d``.

Runs FC Portugal's own gym training (FCPCodebase ``Run_Utils.py``, unmodified; default gym
Basic_Run, option Train: SB3 PPO over ``SubprocVecEnv`` with FCP's default n_envs =
min(16, cpus) training servers plus one evaluation server, all started by FCP itself) for a fixed
wall time, once with the reference rcssserver3d shims first on PATH and once with a temporary
shim folder whose ``rcssserver3d`` and ``simspark`` run gaitforge-server, back to back, and prints
env steps/s for both side by side plus the ratio. Measures only; asserts nothing. Not part of
``make test`` (CI has no FCP)::

    .venv/bin/python bench/fcp_gym_throughput.py --seconds 120

How FCP is driven: ``printf 'N\\n0\\n' | python Run_Utils.py -i localhost -p P -m M`` in FCP's root,
N being the gym's number in FCP's menu (looked up from FCP's scripts/ folders the way Run_Utils.py
numbers them), 0 = Train. FCP then starts ``rcssserver3d --agent-port P+i --server-port M+1000+i``
(i = 0..n_envs) by name from PATH, each in its own session.

gaitforge's shims: ``rcssserver3d`` is a small script that execs a symlink named ``rcssserver3d``
pointing at gaitforge-server (README's drop-in: under that program name gaitforge picks the
rcssserver3d profile, sync + no real time + training fields) with its stdout/stderr appended to a
log in the bench's log folder (FCP throws server output away). ``simspark`` (FCP uses it only for
Test, not Train) does the same through a symlink named ``simspark``, a name that picks the
rcssserver3d profile too.

``--until-done`` runs the training to FCP's own end instead (its total_steps: 50k for Fall), with
``--seconds`` as the limit: the run ends when FCP prints that it killed its servers after
training; the bench then leaves FCP's menu with Ctrl-C, as a user does, and reports FCP's exit
status (0: "ctrl+c pressed, exiting..."). bench/fcp_interop.py uses this for its Fall check.

What is measured: FCP's own progress output, i.e. the table SB3's PPO prints after every rollout
(FCP builds PPO with verbose=1): ``time/total_timesteps`` (env steps summed over the training envs)
and ``time/fps`` (SB3's total_timesteps / wall time since learn() started, so it includes the PPO
updates between rollouts). The window starts when FCP prints SB3's "Using cpu device" (all
servers up, all env agents connected; PPO is built and learn() starts right after) and lasts
``--seconds``; only tables printed inside it count. Reported per server: the last table's fps (the
headline number), iteration 1's fps (pure rollout: env stepping + policy inference, no update
yet), steps and iterations reached, startup time, and whether anything crashed (FCP exited early,
a server FCP started went away, FCP printed an error, gaitforge logged a dropped agent).

Every process is started in its own session and tagged with an environment variable; at the end
of each run (also on errors, Ctrl-C, SIGTERM) FCP's process group is SIGKILLed, then every
process that carries the tag (FCP's servers run in sessions of their own; rcssserver3d ignores
SIGTERM) is SIGKILLed with its process group, and ``pgrep`` confirms none is left on the run's
ports. Folders FCP writes into its tree during the run (scripts/gyms/logs/<gym>_R*, logs/<date>__*)
are moved into the bench's log folder unless ``--keep-fcp-output``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TAG_VAR = "GF_FCP_GYM_BENCH"
LEARN_START = "Using cpu device"  # SB3, printed by PPO(...) right before FCP calls learn()
SB3_ROW = re.compile(r"^\|\s+(fps|iterations|time_elapsed|total_timesteps)\s+\|\s+([-+0-9.eE]+)\s+\|")
ERROR_HINTS = ("Traceback", "Error", "error:", "Exception", "Closing...", "Killed")
#: FCP's own last line of a finished training (Server.kill after learn): not an error.
TRAIN_DONE = re.compile(r"^Killed \d+ rcssserver3d processes starting at \d+")


# ----------------------------------------------------------------------------- processes


def _tagged_pids(token: str) -> dict[int, str]:
    """pid -> cmdline of every process whose environment carries TAG_VAR=token (our descendants)."""
    needle = f"{TAG_VAR}={token}".encode()
    found: dict[int, str] = {}
    me = os.getpid()
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) == me:
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as f:
                env = f.read()
            if needle not in env.split(b"\0"):
                continue
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
            with open(f"/proc/{d}/stat", "rb") as f:
                state = f.read().rsplit(b")", 1)[1].split()[0]
            if state == b"Z":  # a zombie waiting for its parent: already dead
                continue
            found[int(d)] = cmd
        except (OSError, IndexError):
            continue
    return found


def _is_server(cmd: str) -> bool:
    return "--agent-port" in cmd and ("rcssserver3d" in cmd or "simspark" in cmd or "gaitforge" in cmd)


def _kill_tagged(token: str, rounds: int = 40) -> list[str]:
    """SIGKILL every tagged process and its process group until none is left; returns what survived."""
    left: dict[int, str] = {}
    for _ in range(rounds):
        left = _tagged_pids(token)
        if not left:
            return []
        for pid in left:
            try:
                pgid = os.getpgid(pid)
                if pgid != os.getpgid(0):  # never our own group
                    os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        time.sleep(0.25)
    return [f"{p} {c}" for p, c in _tagged_pids(token).items()]


def _become_subreaper() -> None:
    """Orphans of our descendants (FCP's servers after FCP is killed) get re-parented to us, so we reap them."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        pass


def _reap_orphans() -> None:
    """Collect exited orphans (no zombies left behind); only called when no Popen child is waited for."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


class FcpRun:
    """One Run_Utils.py in its own session; its output is read line by line with arrival times."""

    live: list[FcpRun] = []

    def __init__(self, argv: list[str], cwd: str, env: dict, stdin_text: str, log: Path, token: str,
                 close_stdin: bool = True) -> None:
        """``close_stdin``: EOF after ``stdin_text`` (a further prompt fails at once); False keeps stdin
        open and silent, as a terminal nobody types into (FCP's test mode polls stdin for speed input)."""
        self.token = token
        self.lines: list[tuple[float, str]] = []
        self.log = open(log, "w", encoding="utf-8", errors="replace")
        self.p = subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, start_new_session=True)
        FcpRun.live.append(self)
        try:
            self.p.stdin.write(stdin_text.encode())
            if close_stdin:
                self.p.stdin.close()  # EOF after the menu answers: any further prompt fails instead of hanging
            else:
                self.p.stdin.flush()
        except BrokenPipeError:
            pass
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for raw in iter(self.p.stdout.readline, b""):
            t = time.monotonic()
            for part in raw.decode(errors="replace").replace("\r", "\n").split("\n"):
                if part.strip():
                    self.lines.append((t, part.rstrip()))
            self.log.write(raw.decode(errors="replace"))
            self.log.flush()

    def interrupt_until_exit(self, max_signals: int = 5, gap_s: float = 2.0) -> int | None:
        """Press Ctrl-C (SIGINT to FCP's main process) until it exits, as a user leaves FCP's menus.

        Returns its exit status, None if it still runs after ``max_signals`` presses.
        """
        for _ in range(max_signals):
            if self.p.poll() is not None:
                break
            try:
                os.kill(self.p.pid, signal.SIGINT)
            except ProcessLookupError:
                break
            try:
                self.p.wait(gap_s)
            except subprocess.TimeoutExpired:
                pass
        return self.p.poll()

    def stop(self) -> list[str]:
        """SIGKILL FCP's group, then everything tagged (its servers); returns survivors."""
        try:
            if not self.p.stdin.closed:
                self.p.stdin.close()
        except OSError:
            pass
        try:
            os.killpg(self.p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        survivors = _kill_tagged(self.token)
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            pass
        if not [r for r in FcpRun.live if r is not self and r.p.returncode is None]:
            _reap_orphans()
        self.reader.join(5)
        try:
            self.p.stdout.close()
        except OSError:
            pass
        self.log.close()
        if self in FcpRun.live:
            FcpRun.live.remove(self)
        return survivors

    @classmethod
    def stop_all(cls) -> None:
        for r in list(cls.live):
            r.stop()


# ----------------------------------------------------------------------------- ports, FCP


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _ports_in_cmdlines() -> set[int]:
    """Numbers on the command lines of running rcssserver3d/simspark/gaitforge processes (as FCP checks)."""
    out: set[int] = set()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                args = f.read().split(b"\0")
        except OSError:
            continue
        text = b" ".join(args)
        if b"rcssserver3d" in text or b"simspark" in text or b"gaitforge" in text:
            out |= {int(a) for a in args if a.isdigit()}
    return out


def _pick_ports(start: int, n: int, avoid: set[int]) -> tuple[int, int]:
    """Agent port p and monitor port m such that FCP's p-1..p+n, m and m+1000..m+1000+n are all free."""
    busy = _ports_in_cmdlines() | avoid
    p = start
    while p + 1200 + n < 65000:
        m = p + 200
        need = list(range(p - 1, p + n + 1)) + [m] + list(range(m + 1000, m + 1000 + n + 1))
        if not (set(need) & busy) and all(_port_free(x) for x in need):
            avoid.update(need)
            return p, m
        p += 20
    raise SystemExit("no free port range found")


def _menu_number(fcp: Path, gym: str) -> int:
    """The gym's number in Run_Utils.py's first menu (utils first, Server on top, then gyms; both sorted)."""
    ex = {"__init__.py"}
    utils = sorted([f[:-3] for f in os.listdir(fcp / "scripts" / "utils")
                    if f.endswith(".py") and f not in ex and (fcp / "scripts" / "utils" / f).is_file()],
                   key=lambda x: (x != "Server", x))
    gyms = sorted(f[:-3] for f in os.listdir(fcp / "scripts" / "gyms")
                  if f.endswith(".py") and f not in ex and (fcp / "scripts" / "gyms" / f).is_file())
    if gym not in gyms:
        raise SystemExit(f"--gym {gym!r}: not one of FCP's gyms {gyms}")
    return len(utils) + gyms.index(gym)


def _fcp_output_dirs(fcp: Path, gym: str) -> set[Path]:
    out: set[Path] = set()
    g = fcp / "scripts" / "gyms" / "logs"
    if g.is_dir():
        out |= {d for d in g.iterdir() if d.is_dir() and d.name.startswith(f"{gym}_R")}
    lg = fcp / "logs"
    if lg.is_dir():
        out |= {d for d in lg.iterdir() if d.is_dir() and "__" in d.name}
    return out


def _make_gaitforge_shims(shim: Path, gaitforge: str, logdir: Path) -> None:
    link_dir = shim / ".link"
    link_dir.mkdir(parents=True)
    (link_dir / "rcssserver3d").symlink_to(gaitforge)
    q = lambda s: "'" + str(s).replace("'", "'\\''") + "'"
    (shim / "rcssserver3d").write_text(
        "#!/bin/bash\n"
        "# gaitforge as rcssserver3d: run under the program name rcssserver3d (its profile), log kept\n"
        f"exec {q(link_dir / 'rcssserver3d')} \"$@\" >> {q(logdir)}/gaitforge-server-$$.log 2>&1\n")
    (link_dir / "simspark").symlink_to(gaitforge)
    (shim / "simspark").write_text(
        "#!/bin/bash\n"
        "# gaitforge as simspark (FCP's test server): the program name simspark picks the rcssserver3d profile too\n"
        f"exec {q(link_dir / 'simspark')} \"$@\" >> {q(logdir)}/gaitforge-simspark-$$.log 2>&1\n")
    for f in ("rcssserver3d", "simspark"):
        (shim / f).chmod(0o755)


# ----------------------------------------------------------------------------- one run


def _parse_sb3(lines: list[tuple[float, str]], t0: float, t1: float) -> list[dict]:
    """SB3's per-rollout tables printed between t0 and t1 -> [{iterations, total_timesteps, fps, time_elapsed, t}]."""
    dumps: list[dict] = []
    cur: dict = {}
    for t, line in lines:
        m = SB3_ROW.match(line.strip())
        if not m:
            continue
        key, val = m.group(1), float(m.group(2))
        if key == "fps" and cur:
            cur = {}
        cur[key] = val
        if key == "total_timesteps":
            cur["t"] = t
            if t0 <= t <= t1:
                dumps.append(dict(cur))
            cur = {}
    return dumps


def _collect_fcp_output(fcp: Path, opts, kind: str, logdir: Path, before: set[Path],
                        gyms_logs_existed: bool) -> list[str]:
    """Move the folders FCP created in its tree during the run into logdir (unless --keep-fcp-output)."""
    out = []
    for d in sorted(_fcp_output_dirs(fcp, opts.gym) - before):
        if opts.keep_fcp_output:
            out.append(str(d))
            continue
        dest = logdir / f"fcp-output-{kind}" / d.relative_to(fcp)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(d), str(dest))
        out.append(f"{d} -> {dest}")
    g = fcp / "scripts" / "gyms" / "logs"
    if not opts.keep_fcp_output and not gyms_logs_existed and g.is_dir() and not any(g.iterdir()):
        g.rmdir()
    return out


def _run(kind: str, bindir: Path, opts, logdir: Path, menu: int, ports: tuple[int, int],
         until_done: bool = False) -> dict:
    """One training run; ``until_done``: until FCP finished training (``opts.seconds`` the limit), then exit FCP."""
    fcp = Path(opts.fcp)
    token = uuid.uuid4().hex
    p, m = ports
    env = dict(os.environ)
    env["PATH"] = f"{bindir}:{Path(opts.fcp_python).parent}:{env.get('PATH', '')}"
    env.update({"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1", TAG_VAR: token})
    env.pop("GAITFORGE_SERVER_PROFILE", None)
    before = _fcp_output_dirs(fcp, opts.gym)
    gyms_logs_existed = (fcp / "scripts" / "gyms" / "logs").is_dir()
    res: dict = {"kind": kind, "ports": f"agents {p}.., monitors {m + 1000}..", "crashed": [],
                 "load_before": os.getloadavg()[0]}
    argv = [opts.fcp_python, "Run_Utils.py", "-i", "localhost", "-p", str(p), "-m", str(m)]
    res["argv"] = " ".join(argv)
    t_start = time.monotonic()
    run = FcpRun(argv, str(fcp), env, f"{menu}\n0\n", logdir / f"{kind}-fcp.log", token,
                 close_stdin=not until_done)  # an open stdin: FCP waits at its menu after training
    res["finished"] = False
    done_scan = 0  # FCP's lines before this index were looked at for TRAIN_DONE
    servers_seen: dict[int, str] = {}
    t_learn = None
    deadline = t_start + opts.startup_timeout
    try:
        while True:
            now = time.monotonic()
            for pid, cmd in _tagged_pids(token).items():
                if _is_server(cmd) and pid not in servers_seen and "/bin/bash" not in cmd.split(" ")[0]:
                    servers_seen[pid] = cmd
            if t_learn is None:
                for t, line in list(run.lines):
                    if LEARN_START in line:
                        t_learn = t
                        deadline = t_learn + opts.seconds
                        res["startup_s"] = t_learn - t_start
                        break
            if until_done and any(TRAIN_DONE.match(line) for _, line in run.lines[done_scan:]):
                res["finished"] = True
                res["train_s"] = now - (t_learn or t_start)
                res["exit_rc"] = run.interrupt_until_exit()
                if res["exit_rc"] is None:
                    res["crashed"].append("FCP did not exit at Ctrl-C after training")
                elif res["exit_rc"] != 0:
                    res["crashed"].append(f"FCP exited with rc {res['exit_rc']} at Ctrl-C after training")
                break
            done_scan = max(0, len(run.lines) - 1)
            if run.p.poll() is not None:
                res["crashed"].append(f"FCP exited (rc {run.p.returncode}) "
                                      f"{now - (t_learn or t_start):.0f} s after "
                                      f"{'learning started' if t_learn else 'launch'}")
                break
            if now >= deadline:
                if t_learn is None:
                    res["crashed"].append(f"training did not start within {opts.startup_timeout:g} s")
                elif until_done:
                    res["crashed"].append(f"training not finished after {opts.seconds:g} s")
                break
            time.sleep(0.25)
        t_end = time.monotonic()
        alive = _tagged_pids(token)
        gone = [c for pid, c in servers_seen.items() if pid not in alive]
        if gone and run.p.poll() is None and not res["finished"]:
            res["crashed"].append(f"{len(gone)} of {len(servers_seen)} servers gone during the run: "
                                  + "; ".join(gone))
    finally:
        survivors = run.stop()
        res["fcp_output"] = _collect_fcp_output(fcp, opts, kind, logdir, before, gyms_logs_existed)
    res["survivors_after_kill"] = survivors
    res["servers"] = len(servers_seen)
    res["server_argv"] = sorted({re.sub(r"\d+", "N", c) for c in servers_seen.values()})
    res["window_s"] = (t_end - t_learn) if t_learn else 0.0
    res["dumps"] = _parse_sb3(run.lines, t_learn or t_start, t_end) if t_learn else []
    text = [ln for _, ln in run.lines]
    errs = [ln for ln in text if any(h in ln for h in ERROR_HINTS) and not SB3_ROW.match(ln.strip())
            and not TRAIN_DONE.match(ln)]
    if errs:
        res["fcp_errors"] = errs
        if not any("FCP exited" in c for c in res["crashed"]):
            res["crashed"].append(f"FCP printed: {errs[0].strip()[:200]}")
    if any("FCP exited" in c for c in res["crashed"]):
        res["fcp_tail"] = text[-3:]
    for line in text:
        if line.startswith("Model path:"):
            res["model_path"] = line.split(":", 1)[1].strip()
    # gaitforge's own logs (captured by the shims): dropped agents, errors
    if kind == "gaitforge":
        notes = []
        n_srv = len(servers_seen)
        for f in sorted(logdir.glob("gaitforge-*.log")):
            role = f.name
            mpid = re.search(r"-(\d+)\.log$", f.name)
            cmd = servers_seen.get(int(mpid.group(1)), "") if mpid else ""
            mport = re.search(r"--agent-port (\d+)", cmd)
            if mport:
                i = int(mport.group(1)) - p
                role = (f"server {i} (agent port {mport.group(1)}, "
                        + ("FCP's eval env" if i == n_srv - 1 else f"training env {i}") + ")")
            for line in f.read_text(errors="replace").splitlines():
                if " WARNING " in line or " ERROR " in line or "Traceback" in line:
                    notes.append(f"{role}: {line.strip()}")
        res["server_log_notes"] = notes
        drops = [n for n in notes if "drop" in n.lower() or "disconnect" in n.lower() or "sync-timeout" in n]
        if drops:
            res["crashed"].append(f"gaitforge dropped agents ({len(drops)} log lines), first: {drops[0]}")
    return res


#: Ports reserved per run: FCP uses n_envs = min(16, cpus) training servers + 1; the worst case.
N_MARGIN = 17


def run_with_retries(kind: str, bindir: Path, opts, logdir: Path, menu: int, start: int, used: set[int],
                     until_done: bool = False) -> tuple[dict, list[int], int]:
    """:func:`_run` on a fresh port range, again (up to 3 times) when FCP's own psutil check died first.

    Returns (result, every port reserved, the next start port).
    """
    ports_used: list[int] = []

    def reserve(at: int) -> tuple[int, int]:
        ports = _pick_ports(at, N_MARGIN, used)
        ports_used.extend(list(range(ports[0] - 1, ports[0] + N_MARGIN + 1)) + [ports[1]]
                          + list(range(ports[1] + 1000, ports[1] + 1000 + N_MARGIN + 1)))
        return ports

    ports = reserve(start)
    start = ports[0] + 40
    r = _run(kind, bindir, opts, logdir, menu, ports, until_done)
    for attempt in range(2, 5):
        # FCP's Server.check_running_servers() lists every process with psutil and dies on
        # one that turns zombie / exits meanwhile (anyone's, machine wide) before it starts
        # a server: that is not the server's doing, so try again
        log = (logdir / f"{kind}-fcp.log").read_text(errors="replace")
        if r["servers"] or "startup_s" in r or not re.search(r"psutil\.(ZombieProcess|NoSuchProcess)", log):
            break
        note = re.findall(r"psutil\.\w+: .*", log)
        print(f"[fcp_gym_throughput]   FCP's psutil check died before starting servers "
              f"({note[-1] if note else '?'}); attempt {attempt}", file=sys.stderr, flush=True)
        (logdir / f"{kind}-fcp.log").rename(logdir / f"{kind}-fcp-attempt{attempt - 1}.log")
        time.sleep(2)
        ports = reserve(start)
        start = ports[0] + 40
        retried = r.get("retries", []) + [note[-1] if note else "psutil error"]
        r = _run(kind, bindir, opts, logdir, menu, ports, until_done)
        r["retries"] = retried
    return r, ports_used, start


# ----------------------------------------------------------------------------- report


def _pgrep_ports(ports: list[int]) -> str:
    pat = r"--(agent|server)-port (" + "|".join(map(str, ports)) + r")( |$)"
    r = subprocess.run(["pgrep", "-a", "-f", "--", pat], capture_output=True, text=True)
    return r.stdout.strip()


def _summary(res: dict) -> dict:
    d = res["dumps"]
    last = d[-1] if d else None
    first = next((x for x in d if x.get("iterations") == 1), None)
    return {
        "fps_last": last["fps"] if last else None,
        "fps_first": first["fps"] if first else None,
        "steps": int(last["total_timesteps"]) if last else 0,
        "iters": int(last["iterations"]) if last else 0,
        "elapsed": last["time_elapsed"] if last else None,
    }


def _fmt(v, f="{:.0f}") -> str:
    return "-" if v is None else f.format(v)


def _print_report(results: list[dict], opts, menu: int, total_s: float, logdir: Path, stray: str) -> None:
    s = {r["kind"]: _summary(r) for r in results}
    kinds = [r["kind"] for r in results]
    print()
    print(f"FC Portugal gym training throughput: {opts.gym} (menu {menu}) -> Train, "
          f"FCP's SB3 PPO, {opts.seconds:g} s window per server, back to back")
    print("  env steps/s from FCP's own progress output: SB3's per-rollout table (time/fps,")
    print("  time/total_timesteps; steps summed over the training envs); window starts at SB3's "
          f"'{LEARN_START}'")
    print()

    def row(label, vals):
        print(f"  {label:<40}" + "".join(f"{v:<22}" for v in vals))

    row("", kinds + (["gaitforge / reference"] if len(kinds) == 2 else []))

    def ratio(key):
        if len(kinds) != 2:
            return []
        a, b = s.get("reference", {}).get(key), s.get("gaitforge", {}).get(key)
        return [f"{b / a:.2f}" if a and b is not None else "-"]

    row("env steps/s (SB3 fps, last table)", [_fmt(s[k]["fps_last"]) for k in kinds] + ratio("fps_last"))
    row("env steps/s, 1st rollout only", [_fmt(s[k]["fps_first"]) for k in kinds] + ratio("fps_first"))
    row("env steps in window (total_timesteps)", [str(s[k]["steps"]) for k in kinds] + ratio("steps"))
    row("PPO iterations in window", [str(s[k]["iters"]) for k in kinds])
    row("SB3 time_elapsed at last table (s)", [_fmt(s[k]["elapsed"]) for k in kinds])
    row("startup to learn() (s)", [_fmt(r.get("startup_s"), "{:.1f}") for r in results])
    row("servers FCP started", [str(r["servers"]) for r in results])
    row("load average (1 min) before", [f"{r['load_before']:.2f}" for r in results])
    def short(r):
        kinds_ = [("FCP exited", "FCP exited"), ("servers gone", "server died"), ("did not start", "no start"),
                  ("FCP printed", "FCP error"), ("dropped", "agent dropped")]
        got = [lab for key, lab in kinds_ if any(key in c for c in r["crashed"])]
        return ", ".join(got) if got else ("yes" if r["crashed"] else "no")

    row("crashed / dropped", [short(r) for r in results])
    if any("exit_rc" in r or r.get("finished") for r in results) or getattr(opts, "until_done", False):
        row("training finished (FCP's end)", [("yes, {:.0f} s".format(r["train_s"])) if r.get("finished") else "no"
                                              for r in results])
        row("FCP exit status at Ctrl-C", [str(r.get("exit_rc", "-")) for r in results])
    print()
    for r in results:
        print(f"{r['kind']}: {r['argv']}  ({r['ports']})")
        for a in r["server_argv"]:
            print(f"  server argv: {a}")
        for c in r.get("retries", []):
            print(f"  retried: FCP's own psutil server check died before starting any server: {c}")
        for c in r["crashed"]:
            print(f"  CRASH/DROP: {c}")
        for e in r.get("fcp_errors", [])[:8]:
            print(f"  fcp: {e.strip()[:300]}")
        for e in r.get("fcp_tail", []):
            print(f"  fcp output ends: {e.strip()[:300]}")
        for n in r.get("server_log_notes", [])[:8]:
            print(f"  server log: {n[:300]}")
        if len(r.get("server_log_notes", [])) > 8:
            print(f"  server log: ... {len(r['server_log_notes']) - 8} more")
        for d in r["dumps"]:
            print(f"  SB3 table: iteration {d.get('iterations', 0):.0f}  total_timesteps {d['total_timesteps']:.0f}"
                  f"  time_elapsed {d.get('time_elapsed', 0):.0f} s  fps {d.get('fps', 0):.0f}")
        if r["survivors_after_kill"]:
            print(f"  NOT KILLED: {r['survivors_after_kill']}")
        for o in r["fcp_output"]:
            print(f"  FCP output: {o}")
    print()
    print("stray servers on the bench's ports after the runs (pgrep): " + (stray or "none"))
    print(f"wall time {total_s:.0f} s; logs in {logdir}")


# ----------------------------------------------------------------------------- main


def _main(opts) -> int:
    fcp = Path(opts.fcp)
    if not (fcp / "Run_Utils.py").is_file() or not (fcp / "scripts" / "gyms").is_dir():
        raise SystemExit(f"--fcp {fcp}: not an FCPCodebase root (no Run_Utils.py / scripts/gyms)")
    if not os.access(opts.fcp_python, os.X_OK):
        raise SystemExit(f"--fcp-python {opts.fcp_python}: not an executable")
    ref_bin = Path(opts.reference_bin)
    if not os.access(ref_bin / "rcssserver3d", os.X_OK):
        raise SystemExit(f"--reference-bin {ref_bin}: no executable rcssserver3d in it")
    if not os.access(opts.gaitforge_bin, os.X_OK):
        raise SystemExit(f"--gaitforge-bin {opts.gaitforge_bin}: not an executable")
    menu = _menu_number(fcp, opts.gym)
    logdir = Path(opts.logs or tempfile.mkdtemp(prefix="fcp_gym_throughput-"))
    logdir.mkdir(parents=True, exist_ok=True)
    shim = Path(tempfile.mkdtemp(prefix="fcp_gym_shims-"))
    used: set[int] = set()
    plan = []
    if opts.only in (None, "reference"):
        plan.append(("reference", ref_bin))
    if opts.only in (None, "gaitforge"):
        plan.append(("gaitforge", shim))
    results = []
    all_ports: list[int] = []
    t0 = time.monotonic()
    try:
        _make_gaitforge_shims(shim, str(Path(opts.gaitforge_bin).absolute()), logdir)
        start = opts.base_port
        for kind, bindir in plan:
            print(f"[fcp_gym_throughput] {kind}: {opts.gym} training, "
                  f"{opts.seconds:g} s after startup ...", file=sys.stderr, flush=True)
            r, ports_used, start = run_with_retries(kind, bindir, opts, logdir, menu, start, used,
                                                    until_done=opts.until_done)
            all_ports += ports_used
            sm = _summary(r)
            print(f"[fcp_gym_throughput]   {sm['steps']} steps, fps {_fmt(sm['fps_last'])}"
                  + (f"; CRASH/DROP: {r['crashed'][0]}" if r["crashed"] else ""), file=sys.stderr, flush=True)
            results.append(r)
    finally:
        shutil.rmtree(shim, ignore_errors=True)
    stray = _pgrep_ports(all_ports) if all_ports else ""
    _print_report(results, opts, menu, time.monotonic() - t0, logdir, stray)
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fcp", default="/work/ref/fcp", help="FCPCodebase root (FCP runs there)")
    ap.add_argument("--fcp-python", default="/work/ref/fcp-venv/bin/python", help="FCP's venv python")
    ap.add_argument("--reference-bin", default="/work/ref/bin-rcss",
                    help="folder with the reference rcssserver3d/simspark shims (put first on PATH)")
    ap.add_argument("--gaitforge-bin", default=str(REPO / ".venv" / "bin" / "gaitforge-server"),
                    help="gaitforge-server executable (run as rcssserver3d from a temporary shim folder)")
    ap.add_argument("--seconds", type=float, default=120.0, help="training wall time per server after startup")
    ap.add_argument("--gym", default="Basic_Run", help="FCP gym (file name in scripts/gyms)")
    ap.add_argument("--until-done", action="store_true",
                    help="train until FCP's training ends (--seconds is then the limit), then leave FCP with Ctrl-C")
    ap.add_argument("--only", choices=("reference", "gaitforge"), default=None, help="run just one server")
    ap.add_argument("--base-port", type=int, default=25100, help="first agent port tried")
    ap.add_argument("--startup-timeout", type=float, default=90.0,
                    help="seconds from launch until SB3 must have started")
    ap.add_argument("--keep-fcp-output", action="store_true",
                    help="leave the folders FCP writes (model folder, logs) in FCP's tree")
    ap.add_argument("--logs", default=None, help="folder for logs (default: a temp folder)")
    return ap


def main() -> int:
    opts = _parser().parse_args()
    _become_subreaper()

    from stoppable import run_stoppable  # bench/ is on sys.path when this file runs as a script

    return run_stoppable("fcp_gym_throughput", lambda: _main(opts), FcpRun.stop_all)


if __name__ == "__main__":
    sys.exit(main())
