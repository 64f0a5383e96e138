"""FC Portugal's whole codebase against gaitforge (and a reference rcssserver3d): a pass/fail table.

Runs FC Portugal's FCPCodebase, unmodified, against gaitforge in the rcssserver3d profile and,
with ``--reference``, against a reference rcssserver3d, and prints one row per check with the
numbers behind it (also as JSON with ``--json``). It is a benchmark: not part of ``make test``
(CI has no FCP). docs/interop.md has the latest table and what every check means::

    .venv/bin/python bench/fcp_interop.py                       # every check, gaitforge only
    .venv/bin/python bench/fcp_interop.py --reference --only full_team,gf_agent
    .venv/bin/python bench/fcp_interop.py --only basic_run --basic-run-s 300

Checks (``--only``, comma-separated; default all, in this order):

- ``single``: one FCP agent (bench/fcp_fidelity.py's drivers, a fresh server each): handshake,
  localization error, stand, FCP's Walk per robot type, Get_Up.
- ``full_team``: ``Run_Full_Team.py`` (11 agents in one process) and ``--playon-s`` (60) s of
  PlayOn game time after a ``(playMode KickOff_<side>)`` from the monitor port.
- ``start_sh``: FCP's ``start.sh`` (11 ``Run_Player.py`` processes started at once), then the
  same game. FCP's README warns that many agents connecting at once can deadlock rcssserver3d.
- ``fall``: FCP's Fall gym trained to FCP's own end (50k steps), via bench/fcp_gym_throughput.py
  ``--until-done``: FCP's exit status after it, and the steps reached.
- ``basic_run``: FCP's Basic_Run gym training for ``--basic-run-s`` (1800) s with no crash.
- ``gym_test``: FCP's gym test mode (Run_Utils.py -> Fall -> Test) on the Fall model trained
  by ``fall`` (or ``--gym-model DIR``): FCP starts that server as ``simspark``.
- ``gf_agent``: gaitforge's own agent, ``python -m agent_client.walk_test --host --port --monitor-port
  --distance 15 --trials 3`` (its position from See's ``mypos``; no ground-truth extension).

The game checks watch the monitor stream with gaitforge's own reader (viewer.scene.SceneState):
robots (team, unum, torso position), ball, play mode and game time.

Every process runs in its own session and carries a tag in its environment; on exit, on errors,
Ctrl-C and SIGTERM everything started is killed (SIGKILL for rcssserver3d, which ignores
SIGTERM), and the tag is searched for survivors.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(REPO))

import fcp_fidelity as fid  # noqa: E402
import fcp_gym_throughput as gym  # noqa: E402
from stoppable import run_stoppable  # noqa: E402

CHECKS = ("single", "full_team", "start_sh", "fall", "basic_run", "gym_test", "gf_agent")
DEFAULT_REFERENCE = "/work/ref/run_rcssserver3d.sh {agent_port} {monitor_port}"

# -- pass thresholds (docs/interop.md) --
#: Mean of FCP's localization error over the walk probes, m (FCP on rcssserver3d: 9-13 mm).
LOC_ERR_MAX_M = 0.03
#: Standing: head (See mypos) at least this high after 3 s of zero commands, m (rcssserver3d: 0.54).
STAND_HEAD_MIN_M = 0.45
#: FCP's Walk: at least this far in 10 s without a fall, m (rcssserver3d: 7.4-8.5 m).
WALK_MIN_M = 5.0
#: Formation: every player this close to its FCP formation spot before the kick-off, m.
FORMATION_TOL_M = 0.5
#: A player "left its spot" when it got this far from it in PlayOn, m.
LEFT_SPOT_M = 1.0
#: A move this long between two observed monitor updates is a beam, m (walking covers < 0.1 m).
TELEPORT_M = 0.5
#: A player "reached the ball": torso centre this close to the ball in x/y, m.
REACH_M = 0.35
#: The ball "moved": this far from where it was at the kick-off, m.
BALL_MOVED_M = 1.0
#: Torso below this is a fallen robot (for information), m.
FALLEN_TORSO_M = 0.2
#: gaitforge's own walk on the reference: at least this fast (avg over trials), m/s, with no fall.
GF_WALK_MIN_MPS = 0.6
#: FCP's formation (agent/Agent.py init_pos), team frame, by unum.
FCP_FORMATION = {u + 1: p for u, p in enumerate(
    ([-14, 0], [-9, -5], [-9, 0], [-9, 5], [-5, -5], [-5, 0], [-5, 5], [-1, -6], [-1, -2.5], [-1, 2.5], [-1, 6]))}
FCP_ERROR = re.compile(r"Traceback|Error|socket was closed|Closing\.\.\.|Aborting")


# ----------------------------------------------------------------------------- results


@dataclass
class Row:
    """One table row: a check's line per server, ``status`` PASS / FAIL / INFO / SKIP."""

    check: str
    label: str
    cells: dict[str, tuple[str, str]] = field(default_factory=dict)


class Table:
    def __init__(self) -> None:
        self.rows: list[Row] = []

    def put(self, check: str, label: str, kind: str, status: str, text: str) -> None:
        for r in self.rows:
            if r.check == check and r.label == label:
                r.cells[kind] = (status, text)
                return
        self.rows.append(Row(check, label, {kind: (status, text)}))

    def markdown(self, kinds: list[str]) -> str:
        out = ["| check | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
        for r in self.rows:
            cells = []
            for k in kinds:
                st, tx = r.cells.get(k, ("", "not run"))
                cells.append((f"**{st}** " if st else "") + tx.replace("|", "/"))
            out.append(f"| {r.check}: {r.label} | " + " | ".join(cells) + " |")
        return "\n".join(out)


def _ok(flag: bool) -> str:
    return "PASS" if flag else "FAIL"


# ----------------------------------------------------------------------------- monitor watcher


class MonitorWatcher(threading.Thread):
    """Reads a server's monitor stream into a SceneState and keeps the game checks' figures.

    Every message is applied; every ``observe_every``-th one is looked at (positions, ball,
    play mode). Figures under ``lock``.
    """

    def __init__(self, port: int, observe_every: int = 2) -> None:
        super().__init__(daemon=True)
        from simwire.framing import FrameDecoder
        from viewer.scene import SceneState

        deadline = time.monotonic() + 20
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        self.sock.settimeout(None)
        self.decoder = FrameDecoder(64 * 1024 * 1024)
        self.scene = SceneState()
        self.observe_every = observe_every
        self.lock = threading.Lock()
        self.messages = 0
        self.bad_messages = 0
        self.last_message_t = time.monotonic()
        self.closed = False
        #: What stopped the reader, if not the server closing the stream.
        self.error: str | None = None
        # the latest look
        self.mode: str | None = None
        self.game_time_s = 0.0
        self.players: dict[tuple[str, int], tuple[float, float, float]] = {}
        self.ball: tuple[float, float, float] | None = None
        # PlayOn figures
        self.kickoff_ball: tuple[float, float, float] | None = None
        self.playon_s = 0.0
        self.ball_max_move_m = 0.0
        self.min_ball_dist_m = math.inf
        self.min_ball_unum: int | None = None
        self.teleports: list[str] = []
        self.spot_max_m: dict[int, float] = {}
        self.fallen_max = 0
        self.fallen_sum = 0
        self.fallen_samples = 0
        self.min_players_in_play = 99
        #: Game seconds per play mode (game time runs in every mode but BeforeKickOff).
        self.mode_s: dict[str, float] = {}
        self.team_side: str | None = None
        self._prev: tuple[str | None, float, dict] | None = None
        self.start()

    def send(self, command: str) -> None:
        from simwire.framing import encode_frame

        self.sock.sendall(encode_frame(command.encode()))

    def run(self) -> None:
        try:
            while True:
                data = self.sock.recv(1 << 16)
                if not data:
                    break
                for frame in self.decoder.feed(data):
                    self._message(frame.decode("ascii", errors="replace"))
        except OSError:
            pass
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
        self.closed = True

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def _message(self, text: str) -> None:
        from viewer.scene import SceneError

        try:
            self.scene.apply(text)
        except SceneError:
            with self.lock:
                self.bad_messages += 1
            return
        with self.lock:
            self.messages += 1
            self.last_message_t = time.monotonic()
            if self.messages % self.observe_every:
                return
        self._observe()

    def _observe(self) -> None:
        g = self.scene.game
        players = {(r.side, r.unum): r.torso_pos_m for r in self.scene.robots()
                   if r.unum is not None and r.side in ("left", "right")}
        ball = self.scene.ball_pos_m
        with self.lock:
            self.mode, self.game_time_s, self.players, self.ball = g.play_mode, g.time_s, players, ball
            prev = self._prev
            if prev is not None and prev[0] == self.mode and 0 < g.time_s - prev[1] < 1.0:
                self.mode_s[self.mode] = self.mode_s.get(self.mode, 0.0) + g.time_s - prev[1]
            if self.mode is not None and self.mode.startswith("KickOff") and self.kickoff_ball is None:
                self.kickoff_ball = ball
            if self.mode == "PlayOn" and ball is not None:
                if self.kickoff_ball is None:
                    self.kickoff_ball = ball
                if prev is not None and prev[0] == "PlayOn":
                    dt = g.time_s - prev[1]
                    if 0 < dt < 1.0:
                        self.playon_s += dt
                    for key, pos in players.items():
                        old = prev[2].get(key)
                        if old is not None and math.dist(old[:2], pos[:2]) > TELEPORT_M:
                            self.teleports.append(f"{key[0]} {key[1]} jumped {math.dist(old[:2], pos[:2]):.2f} m "
                                                  f"at t={g.time_s:.2f}")
                self.ball_max_move_m = max(self.ball_max_move_m, math.dist(self.kickoff_ball[:2], ball[:2]))
                fallen = 0
                for (side, unum), pos in players.items():
                    d = math.dist(pos[:2], ball[:2])
                    if d < self.min_ball_dist_m:
                        self.min_ball_dist_m, self.min_ball_unum = d, unum
                    spot = _spot(side, unum)
                    if spot is not None:
                        self.spot_max_m[unum] = max(self.spot_max_m.get(unum, 0.0), math.dist(spot, pos[:2]))
                    fallen += pos[2] < FALLEN_TORSO_M
                self.fallen_max = max(self.fallen_max, fallen)
                self.fallen_sum += fallen
                self.fallen_samples += 1
                self.min_players_in_play = min(self.min_players_in_play, len(players))
            self._prev = (self.mode, g.time_s, players)

    def formation_error(self, side: str) -> float | None:
        """Largest distance of a player of ``side`` from its FCP spot, m (None unless all 11 are there)."""
        with self.lock:
            pos = {u: p for (s, u), p in self.players.items() if s == side}
        if set(pos) != set(FCP_FORMATION):
            return None
        return max(math.dist(_spot(side, u), p[:2]) for u, p in pos.items())


def _spot(side: str, unum: int) -> tuple[float, float] | None:
    p = FCP_FORMATION.get(unum)
    if p is None:
        return None
    return (p[0], p[1]) if side == "left" else (-p[0], -p[1])


# ----------------------------------------------------------------------------- helpers


def _server(opts, kind: str, logdir: Path, tag: str) -> tuple[fid.Proc, int, int]:
    template = opts.reference if kind == "reference" else opts.gaitforge
    return fid._start_server(kind, template, logdir, tag, opts.startup_timeout)


def _fcp_env(token: str | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env["PATH"] = f"{Path(OPTS.fcp_python).parent}:{env.get('PATH', '')}"  # start.sh runs python3
    if token is not None:
        env[gym.TAG_VAR] = token
    return env


def _collect_fcp_logs(before: set[Path], logdir: Path, name: str) -> None:
    """Move the log folders FCP wrote into its tree during a run (logs/<date>__*) to logdir."""
    fcp = Path(OPTS.fcp)
    for d in sorted(gym._fcp_output_dirs(fcp, "-") - before):
        dest = logdir / f"fcp-logs-{name}" / d.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(d), str(dest))


def _fcp_errors(log: Path) -> list[str]:
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return []
    return [ln.strip()[:200] for ln in text.replace("\r", "\n").splitlines() if FCP_ERROR.search(ln)]


def _server_notes(log: Path) -> list[str]:
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return []
    return [ln.strip()[:200] for ln in text.splitlines() if " WARNING " in ln or " ERROR " in ln or "Traceback" in ln]


# ----------------------------------------------------------------------------- single agent


def check_single(kind: str, logdir: Path, table: Table) -> dict:
    fopts = fid._parser().parse_args([])
    fopts.fcp, fopts.fcp_python = OPTS.fcp, OPTS.fcp_python
    fopts.gaitforge, fopts.reference = OPTS.gaitforge, OPTS.reference
    fopts.startup_timeout = OPTS.startup_timeout
    out: dict = {}
    types = [int(t) for t in OPTS.types.split(",")]
    _log(f"single on {kind}: rest ...")
    out["rest"] = rest = fid._run_driver(fopts, "rest", kind, 0, logdir)
    out["walk"] = {}
    for t in types:
        _log(f"single on {kind}: walk type {t} ...")
        out["walk"][t] = fid._run_driver(fopts, "walk", kind, t, logdir)
    _log(f"single on {kind}: getup ...")
    out["getup"] = getup = fid._run_driver(fopts, "getup", kind, 0, logdir)

    runs = [rest, getup, *out["walk"].values()]
    errs = [r["error"].splitlines()[0] for r in runs if "error" in r]
    sides = {r.get("side_left") for r in runs if "error" not in r}
    table.put("single", "handshake (scene, init, team side)", kind,
              _ok(not errs and sides == {True}),
              f"{len(runs) - len(errs)}/{len(runs)} agents connected and joined, side "
              + ("left" if sides == {True} else str(sides)) + (f"; {errs[0]}" if errs else ""))
    locs = {t: r.get("loc_err_mean_m") for t, r in out["walk"].items() if "error" not in r}
    vals = [v for v in locs.values() if v is not None]
    mean = sum(vals) / len(vals) if vals else None
    table.put("single", "localization error (FCP's, walking)", kind,
              _ok(mean is not None and len(vals) == len(types) and mean <= LOC_ERR_MAX_M),
              ("-" if mean is None else f"mean {1000 * mean:.1f} mm (per type "
               + ", ".join(f"{1000 * v:.0f}" if v is not None else "-" for v in locs.values()) + f"); "
               f"limit {1000 * LOC_ERR_MAX_M:.0f} mm"))
    if "error" in rest:
        table.put("single", "stand (3 s of zero commands)", kind, "FAIL", rest["error"].splitlines()[0])
    else:
        fz = rest["frp_z"]
        table.put("single", "stand (3 s of zero commands)", kind,
                  _ok(rest["head_z_gt"] >= STAND_HEAD_MIN_M),
                  f"head z {rest['head_z_gt']:.3f} m, max joint angle {rest['max_abs_joint_deg']:.2f} deg, "
                  f"FRP z rf/lf {fz.get('rf') or 0:.1f}/{fz.get('lf') or 0:.1f} N")
    for t, r in out["walk"].items():
        if "error" in r:
            table.put("single", f"FCP Walk 10 s, type {t}", kind, "FAIL", r["error"].splitlines()[0])
            continue
        table.put("single", f"FCP Walk 10 s, type {t}", kind, _ok(not r["fell"] and r["distance_m"] >= WALK_MIN_M),
                  f"{r['distance_m']:.2f} m, drift max {r['dy_max_m']:.2f} m, "
                  + (f"fell at {r['fell_at_s']:.1f} s" if r["fell"] else "no fall"))
    if "error" in getup:
        table.put("single", "FCP Get_Up, 5 falls", kind, "FAIL", getup["error"].splitlines()[0])
    else:
        falls = getup["falls"]
        ok = [f for f in falls if f["recovered"]]
        table.put("single", "FCP Get_Up, 5 falls", kind, _ok(len(ok) == len(falls)),
                  f"{len(ok)}/{len(falls)} up (" + ", ".join(
                      f"{f['fall'].replace('Fall_', '').lower()} {'up' if f['recovered'] else 'not up'}"
                      for f in falls) + ")")
    return out


# ----------------------------------------------------------------------------- team game


def _team_game(kind: str, how: str, logdir: Path) -> dict:
    """Start a server, FCP's team (``how``: full_team | start_sh), a watcher; kick off; play."""
    res: dict = {"how": how}
    t0 = time.monotonic()
    server, ap, mp = _server(OPTS, kind, logdir, how)
    watcher = None
    token = uuid.uuid4().hex
    fcp = Path(OPTS.fcp)
    before = gym._fcp_output_dirs(fcp, "-")
    log = logdir / f"{how}-{kind}-fcp.log"
    team: fid.Proc | None = None
    try:
        watcher = MonitorWatcher(mp)
        if how == "full_team":
            argv = [OPTS.fcp_python, "Run_Full_Team.py", "-i", "127.0.0.1", "-p", str(ap), "-m", str(mp),
                    "-t", "FCPortugal", "-D", "0"]
        else:
            argv = ["bash", "start.sh", "127.0.0.1", str(ap)]
        res["argv"] = " ".join(argv)
        team = fid.Proc(argv, log, cwd=fcp, env=_fcp_env(token))
        t_launch = time.monotonic()
        phase = "join"
        res.update(joined=0, join_s=None, formation_err_m=None, kickoff_sent=False, outcome=None)
        next_report = time.monotonic() + 30
        players_alive = lambda: [c for c in gym._tagged_pids(token).values()
                                 if "Run_Player.py" in c or "Run_Full_Team.py" in c]
        while True:
            time.sleep(0.5)
            now = time.monotonic()
            with watcher.lock:
                side_counts: dict[str, int] = {}
                for (s, _u) in watcher.players:
                    side_counts[s] = side_counts.get(s, 0) + 1
                silent = now - watcher.last_message_t
                playon = watcher.playon_s
            side = max(side_counts, key=side_counts.get) if side_counts else None
            n = side_counts.get(side, 0) if side else 0
            res["joined"] = max(res["joined"], n)
            procs = players_alive()
            res["processes_alive"] = len(procs)
            if not procs:
                res["outcome"] = f"every FCP process exited during {phase}"
                break
            if how == "full_team" and team.p.poll() is not None:
                res["outcome"] = f"Run_Full_Team.py exited (rc {team.p.returncode}) during {phase}"
                break
            if how == "start_sh" and phase != "join" and len(procs) < 11:
                res["outcome"] = f"{11 - len(procs)} Run_Player.py processes exited during {phase}"
                break
            if server.p.poll() is not None:
                res["outcome"] = f"the server exited (rc {server.p.returncode}) during {phase}"
                break
            if watcher.error is not None:
                res["outcome"] = f"the bench's monitor reader failed: {watcher.error}"
                break
            if silent > OPTS.stall_s:
                res["outcome"] = (f"no monitor message for {silent:.0f} s during {phase} "
                                  f"({res['joined']}/11 joined): the simulation stopped")
                break
            if now >= next_report:
                next_report = now + 30
                with watcher.lock:
                    _log(f"  {how}/{kind}: {phase}, {n}/11 joined, mode {watcher.mode}, game time "
                         f"{watcher.game_time_s:.1f} s, PlayOn {playon:.1f} s, {watcher.messages} monitor messages")
            if phase == "join":
                if n == 11:
                    res["join_s"] = now - t_launch
                    res["side"] = watcher.team_side = side
                    phase, t_phase = "formation", now
                elif now - t_launch > OPTS.join_timeout:
                    res["outcome"] = f"only {n}/11 joined in {OPTS.join_timeout:g} s"
                    break
            elif phase == "formation":
                err = watcher.formation_error(side)
                res["formation_err_m"] = err
                if (err is not None and err <= FORMATION_TOL_M) or now - t_phase > OPTS.formation_timeout:
                    watcher.send(f"(playMode KickOff_{side.capitalize()})")
                    res["kickoff_sent"] = True
                    phase, t_phase = "play", now
            elif phase == "play":
                if playon >= OPTS.playon_s:
                    res["outcome"] = "played"
                    break
                with watcher.lock:
                    kickoff_s = sum(v for k, v in watcher.mode_s.items() if k.startswith("KickOff"))
                if kickoff_s > OPTS.kickoff_limit_s:  # rcssserver3d drops the ball after RuleDropBallTime (15 s)
                    res["outcome"] = (f"kick-off not taken in {kickoff_s:.0f} game s (rcssserver3d drops the "
                                      "ball after its RuleDropBallTime, 15 s)")
                    break
                if now - t_phase > OPTS.game_timeout:
                    res["outcome"] = f"only {playon:.1f} s of PlayOn in {OPTS.game_timeout:g} s"
                    break
        res["wall_s"] = time.monotonic() - t0
        res["processes_alive"] = len(players_alive())
        with watcher.lock:
            res.update(
                messages=watcher.messages, bad_messages=watcher.bad_messages, play_mode=watcher.mode,
                game_time_s=watcher.game_time_s, playon_s=watcher.playon_s,
                ball_max_move_m=watcher.ball_max_move_m,
                min_ball_dist_m=None if math.isinf(watcher.min_ball_dist_m) else watcher.min_ball_dist_m,
                min_ball_unum=watcher.min_ball_unum, teleports=watcher.teleports[:20],
                teleport_count=len(watcher.teleports),
                spot_max_m=dict(sorted(watcher.spot_max_m.items())),
                fallen_max=watcher.fallen_max,
                fallen_mean=(watcher.fallen_sum / watcher.fallen_samples) if watcher.fallen_samples else None,
                min_players_in_play=None if watcher.min_players_in_play == 99 else watcher.min_players_in_play,
                mode_s={k: round(v, 2) for k, v in watcher.mode_s.items()},
                final_ball=watcher.ball,
                final_players={f"{s_} {u}": [round(c, 2) for c in p] for (s_, u), p in sorted(watcher.players.items())})
    finally:
        if watcher is not None:
            watcher.close()
        if team is not None:
            team.stop()
        left = gym._kill_tagged(token)
        server.stop()
        _collect_fcp_logs(before, logdir, f"{how}-{kind}")
    res["left_after_kill"] = left
    try:
        fcp_text = log.read_text(errors="replace")
    except OSError:
        fcp_text = ""
    res["fcp_connected"] = len(re.findall(r"Connected agent \d+", fcp_text))
    res["fcp_errors"] = _fcp_errors(log)[:10]
    res["server_notes"] = _server_notes(server.log_path)[:10]
    return res


def _team_rows(check: str, kind: str, res: dict, table: Table, run: str = "") -> None:
    """The game check's rows; ``run`` (e.g. " #2") tells repeated runs apart."""
    played = res.get("outcome") == "played"
    table.put(check, "all 11 joined" + run, kind, _ok(res.get("joined") == 11),
              f"{res.get('joined', 0)}/11" + (f" in {res['join_s']:.0f} s wall" if res.get("join_s") else "")
              + ("" if res.get("joined") == 11 else f" ({res.get('fcp_connected', 0)} connected)")
              + ("" if res.get("joined") == 11 else f"; {res.get('outcome')}"))
    errs = res.get("fcp_errors", [])
    no_exit = played and not errs and res.get("processes_alive", 0) >= 1 and (res.get("min_players_in_play") or 0) >= 11
    parts = [f"{res.get('playon_s', 0):.1f} s PlayOn in {res.get('wall_s', 0):.0f} s wall"]
    if res.get("min_players_in_play"):
        parts.append(f"{res['min_players_in_play']} players at least")
    if not played:
        parts.append(str(res.get("outcome")))
    if errs:
        parts.append(f"FCP printed: {errs[0]}")
    if not played and res.get("mode_s"):
        parts.append(f"game s per mode: {res['mode_s']}")
    table.put(check, f"{OPTS.playon_s:g} s of PlayOn, no agent exit" + run, kind, _ok(no_exit), "; ".join(parts))
    err = res.get("formation_err_m")
    spots = res.get("spot_max_m") or {}
    left = sum(d > LEFT_SPOT_M for d in spots.values())
    tele = res.get("teleport_count", 0)
    table.put(check, "beamed to formation, then stopped beaming" + run, kind,
              _ok(err is not None and err <= FORMATION_TOL_M and left >= 2 and tele == 0),
              ("formation error " + (f"{err:.2f} m" if err is not None else "-")
               + f"; in PlayOn {left}/11 left their spot by > {LEFT_SPOT_M:g} m, {tele} beams/jumps"))
    dist, moved = res.get("min_ball_dist_m"), res.get("ball_max_move_m", 0.0)
    table.put(check, "a player reached the ball, the ball moved" + run, kind,
              _ok(dist is not None and dist <= REACH_M and moved >= BALL_MOVED_M),
              (f"closest {dist:.2f} m (unum {res.get('min_ball_unum')})" if dist is not None else "no PlayOn")
              + f"; ball moved up to {moved:.2f} m from the kick-off spot")
    fm = res.get("fallen_mean")
    table.put(check, "fallen players (information)" + run, kind, "INFO",
              "-" if fm is None else f"mean {fm:.1f}, at most {res.get('fallen_max')} at once")


def check_team(check: str, kind: str, logdir: Path, table: Table) -> dict | list[dict]:
    runs = []
    for i in range(1, OPTS.team_runs + 1):
        _log(f"{check} on {kind}" + (f", run {i}/{OPTS.team_runs}" if OPTS.team_runs > 1 else "") + " ...")
        sub = logdir / f"{check}-{kind}-{i}" if OPTS.team_runs > 1 else logdir
        sub.mkdir(exist_ok=True)
        res = _team_game(kind, check, sub)
        _team_rows(check, kind, res, table, f" #{i}" if OPTS.team_runs > 1 else "")
        _log(f"  {res.get('outcome')}; joined {res.get('joined')}, PlayOn {res.get('playon_s', 0):.1f} s")
        runs.append(res)
    return runs[0] if len(runs) == 1 else runs


# ----------------------------------------------------------------------------- gyms


def _gym_opts(name: str, seconds: float):
    g = gym._parser().parse_args([])
    g.fcp, g.fcp_python, g.gym, g.seconds = OPTS.fcp, OPTS.fcp_python, name, seconds
    g.startup_timeout, g.keep_fcp_output = OPTS.gym_startup_timeout, False
    return g


def _bindir(kind: str, logdir: Path) -> Path:
    """The folder put first on PATH for FCP's gyms; gaitforge's shims log into ``logdir`` (gym._run reads them)."""
    if kind == "reference":
        return Path(OPTS.reference_bin)
    shim = logdir / "gaitforge-shims"
    if not shim.exists():
        gym._make_gaitforge_shims(shim, str(Path(OPTS.gaitforge_bin).absolute()), logdir)
    return shim


PORTS_USED: set[int] = set()
NEXT_PORT = [25100]


def check_fall(kind: str, logdir: Path, table: Table) -> dict:
    _log(f"fall on {kind}: FCP's Fall gym to the end of its training (limit {OPTS.fall_limit_s:g} s) ...")
    g = _gym_opts("Fall", OPTS.fall_limit_s)
    sub = logdir / f"fall-{kind}"
    sub.mkdir(exist_ok=True)
    r, _, NEXT_PORT[0] = gym.run_with_retries(kind, _bindir(kind, sub), g, sub, gym._menu_number(Path(OPTS.fcp), "Fall"),
                                              NEXT_PORT[0], PORTS_USED, until_done=True)
    s = gym._summary(r)
    r["summary"] = s
    models = [o.split(" -> ")[1] for o in r.get("fcp_output", []) if " -> " in o and "/Fall_R" in o]
    r["model_dir"] = models[0] if models else None
    if r["model_dir"]:
        MODELS[kind] = r["model_dir"]
    ok = r.get("finished") and s["steps"] >= 50000 and r.get("exit_rc") == 0 and not r["crashed"]
    table.put("fall", "Fall gym trained to FCP's end (50k steps)", kind, _ok(bool(ok)),
              f"{s['steps']} steps, {s['iters']} PPO iterations"
              + (f", {r['train_s'] / 60:.1f} min" if r.get("train_s") else "")
              + f", {_fmt(s['fps_last'])} steps/s; FCP exit status {r.get('exit_rc', '-')}"
              + (f"; {r['crashed'][0][:160]}" if r["crashed"] else ""))
    _log(f"  {s['steps']} steps, finished={r.get('finished')}, rc={r.get('exit_rc')}, crashed={r['crashed'][:1]}")
    return r


def check_basic_run(kind: str, logdir: Path, table: Table) -> dict:
    _log(f"basic_run on {kind}: {OPTS.basic_run_s:g} s of FCP's Basic_Run training ...")
    g = _gym_opts("Basic_Run", OPTS.basic_run_s)
    sub = logdir / f"basic_run-{kind}"
    sub.mkdir(exist_ok=True)
    r, _, NEXT_PORT[0] = gym.run_with_retries(kind, _bindir(kind, sub), g, sub,
                                              gym._menu_number(Path(OPTS.fcp), "Basic_Run"),
                                              NEXT_PORT[0], PORTS_USED)
    s = gym._summary(r)
    r["summary"] = s
    ok = not r["crashed"] and r["window_s"] >= OPTS.basic_run_s - 5 and s["steps"] > 0
    table.put("basic_run", f"Basic_Run gym training {OPTS.basic_run_s / 60:g} min, no crash", kind, _ok(ok),
              f"{r['window_s'] / 60:.1f} min, {s['steps']} steps, {_fmt(s['fps_last'])} steps/s"
              + (f"; {r['crashed'][0][:160]}" if r["crashed"] else "; no crash, no dropped agent"))
    _log(f"  {s['steps']} steps in {r['window_s']:.0f} s, crashed={r['crashed'][:1]}")
    return r


MODELS: dict[str, str] = {}
EPISODE = re.compile(r"Episode:\s+(\d+)\s+Ep\.Length:\s+(\d+)")


def check_gym_test(kind: str, logdir: Path, table: Table) -> dict:
    """FCP's Test of the Fall gym: FCP starts one server as ``simspark`` and runs the model."""
    label = "gym test mode (server started as simspark)"
    model = OPTS.gym_model or MODELS.get(kind) or MODELS.get("gaitforge") or MODELS.get("reference")
    if not model or not Path(model).is_dir():
        table.put("gym_test", label, kind, "SKIP", "no Fall model: run the fall check first or give --gym-model DIR")
        return {"skipped": "no model"}
    fcp = Path(OPTS.fcp)
    gl = fcp / "scripts" / "gyms" / "logs"
    existed = gl.is_dir()
    gl.mkdir(exist_ok=True)
    token = uuid.uuid4().hex
    name = f"{Path(model).name}_interop_{token[:8]}"
    work = gl / name
    shutil.copytree(model, work)
    os.utime(work)
    res: dict = {"model": model, "kind": kind}
    run = None
    sub = logdir / f"gym_test-{kind}"
    sub.mkdir(exist_ok=True)
    try:
        folders = sorted([f for f in os.listdir(gl) if (gl / f).is_dir()],
                         key=lambda f: os.path.getmtime(gl / f), reverse=True)  # FCP's order
        zips = sorted([m[:-4] for m in os.listdir(work) if m.endswith(".zip")],
                      key=lambda m: os.path.getmtime(work / (m + ".zip")), reverse=True)
        pick = "last_model" if "last_model" in zips else zips[0]
        res["model_file"] = pick
        p, m = gym._pick_ports(NEXT_PORT[0], 2, PORTS_USED)
        NEXT_PORT[0] = p + 40
        bindir = _bindir(kind, sub)
        env = _fcp_env(token)
        env["PATH"] = f"{bindir}:{env['PATH']}"
        env.pop("GAITFORGE_SERVER_PROFILE", None)
        argv = [OPTS.fcp_python, "Run_Utils.py", "-i", "localhost", "-p", str(p), "-m", str(m)]
        menu = gym._menu_number(fcp, "Fall")
        answers = f"{menu}\n1\n{folders.index(name)}\n{zips.index(pick)}\n"
        res["argv"] = " ".join(argv) + "  <<< " + answers.replace("\n", " ")
        for attempt in range(1, 4):
            t0 = time.monotonic()
            run = gym.FcpRun(argv, str(fcp), env, answers, sub / f"fcp-{attempt}.log", token, close_stdin=False)
            first_episode = None
            servers_seen = 0
            while True:
                time.sleep(0.5)
                now = time.monotonic()
                servers_seen = max(servers_seen, sum(gym._is_server(c) for c in gym._tagged_pids(token).values()))
                eps = [EPISODE.search(ln) for _, ln in list(run.lines)]
                eps = [int(e.group(1)) for e in eps if e]
                if eps and first_episode is None:
                    first_episode = now
                if run.p.poll() is not None:
                    res["exited"] = f"FCP exited (rc {run.p.returncode}) before Ctrl-C"
                    break
                if first_episode is not None and now - first_episode >= OPTS.gym_test_s:
                    break
                if first_episode is None and now - t0 > OPTS.gym_startup_timeout:
                    res["exited"] = f"no episode within {OPTS.gym_startup_timeout:g} s"
                    break
            text = "\n".join(ln for _, ln in run.lines)
            if not ("exited" in res and servers_seen == 0
                    and re.search(r"psutil\.(ZombieProcess|NoSuchProcess)", text)):
                break
            # FCP's own psutil server check died on someone's zombie before starting its server
            res.setdefault("retries", []).append(re.findall(r"psutil\.\w+: .*", text)[-1:])
            res.pop("exited")
            run.stop()
            time.sleep(2)
        res["episodes"] = max(eps) if eps else 0
        res["test_s"] = (time.monotonic() - first_episode) if first_episode else 0.0
        servers = [c for c in gym._tagged_pids(token).values() if gym._is_server(c)]
        res["server_argv"] = sorted({re.sub(r"\d+", "N", c) for c in servers})
        res["exit_rc"] = run.interrupt_until_exit() if run.p.poll() is None else run.p.returncode
    finally:
        survivors = run.stop() if run is not None else []
        gym._reap_orphans()
        shutil.move(str(work), str(sub / name))  # the model with FCP's test.csv / .pkl export
        if not existed and not any(gl.iterdir()):
            gl.rmdir()
    res["survivors"] = survivors
    lines = [ln for _, ln in run.lines]
    res["fcp_errors"] = [ln[:200] for ln in lines if FCP_ERROR.search(ln)][:10]
    profile = None
    if kind == "gaitforge":
        for f in sub.glob("gaitforge-simspark-*.log"):
            m_ = re.search(r"listening: .*\((sync=\S+ real-time=\S+)", f.read_text(errors="replace"))
            if m_:
                profile = m_.group(1)
        res["simspark_profile"] = profile
    ok = (res["episodes"] >= 1 and "exited" not in res and not res["fcp_errors"] and res["exit_rc"] == 0
          and (kind != "gaitforge" or profile == "sync=on real-time=off"))
    table.put("gym_test", label, kind, _ok(ok),
              f"{res['episodes']} episodes in {res['test_s']:.0f} s; FCP exit status {res['exit_rc']} at Ctrl-C"
              + (f"; server: {profile}" if profile else "")
              + (f"; {res['exited']}" if "exited" in res else "")
              + (f"; FCP printed: {res['fcp_errors'][0]}" if res["fcp_errors"] else ""))
    _log(f"  gym_test: {res['episodes']} episodes, rc {res['exit_rc']}, profile {profile}")
    return res


# ----------------------------------------------------------------------------- gaitforge's agent


def check_gf_agent(kind: str, logdir: Path, table: Table) -> dict:
    _log(f"gf_agent on {kind}: walk_test --distance {OPTS.walk_distance:g} --trials {OPTS.walk_trials} ...")
    server, ap, mp = _server(OPTS, kind, logdir, "gf_agent")
    out = logdir / f"gf_agent-{kind}.json"
    # --monitor-port: each trial sets PlayOn there, since rcssserver3d moves a robot that crosses the
    # halfway line before kick-off back into its own half (walk_test's own server does not).
    argv = [OPTS.gaitforge_python, "-m", "agent_client.walk_test", "--host", "127.0.0.1", "--port", str(ap),
            "--monitor-port", str(mp), "--distance", f"{OPTS.walk_distance:g}", "--trials", str(OPTS.walk_trials),
            "--json", str(out)]
    res: dict = {"argv": " ".join(argv)}
    try:
        p = fid.Proc(argv, logdir / f"gf_agent-{kind}.log", cwd=REPO, env=dict(os.environ))
        try:
            p.p.wait(OPTS.walk_timeout)
        except subprocess.TimeoutExpired:
            res["error"] = f"walk_test timed out after {OPTS.walk_timeout:g} s"
        p.stop()
        res["rc"] = p.p.returncode
    finally:
        server.stop()
    doc = json.loads(out.read_text()) if out.is_file() else {}
    res.update(doc)
    s = doc.get("summary")
    if not s:
        table.put("gf_agent", f"gaitforge's agent: walk {OPTS.walk_distance:g} m x {OPTS.walk_trials}", kind, "FAIL",
                  res.get("error") or doc.get("error") or f"no result (rc {res.get('rc')})")
        return res
    sp = s["speed_mps"]
    trials = doc.get("trials", [])
    src = {t.get("position_source") for t in trials}
    fell = [t for t in trials if t.get("fell")]
    fell_text = ("; fell after " + ", ".join(f"{t['distance_m']:.1f} m in {t['elapsed_s']:.1f} s" for t in fell)
                 if fell else "")
    ok = s["falls"] == 0 and s["reached"] == s["trials"] and sp["avg"] is not None and sp["avg"] >= GF_WALK_MIN_MPS
    table.put("gf_agent", f"gaitforge's agent: walk {OPTS.walk_distance:g} m x {OPTS.walk_trials}", kind, _ok(ok),
              (f"{sp['avg']:.3f} m/s avg ({sp['min']:.3f}-{sp['max']:.3f})" if sp["avg"] is not None else "no trial reached")
              + f", falls {s['falls']}/{s['trials']}{fell_text}, drift max {s['max_drift_m']:.2f} m; "
              f"limit >= {GF_WALK_MIN_MPS} m/s, no fall; position from {'/'.join(sorted(map(str, src)))}")
    _log(f"  {sp['avg']} m/s, falls {s['falls']}")
    return res


# ----------------------------------------------------------------------------- main


def _fmt(v, f="{:.0f}") -> str:
    return "-" if v is None else f.format(v)


def _log(msg: str) -> None:
    print(f"[fcp_interop {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


RUNNERS = {
    "single": check_single,
    "full_team": lambda k, d, t: check_team("full_team", k, d, t),
    "start_sh": lambda k, d, t: check_team("start_sh", k, d, t),
    "fall": check_fall,
    "basic_run": check_basic_run,
    "gym_test": check_gym_test,
    "gf_agent": check_gf_agent,
}


def _stop_everything() -> None:
    gym.FcpRun.stop_all()
    fid.Proc.stop_all()
    left = gym._kill_tagged(TOKEN)
    gym._reap_orphans()
    if left:
        print(f"[fcp_interop] NOT KILLED: {left}", file=sys.stderr)


def _main() -> int:
    o = OPTS
    fcp = Path(o.fcp)
    if not (fcp / "Run_Full_Team.py").is_file():
        raise SystemExit(f"--fcp {fcp}: not an FCPCodebase root (no Run_Full_Team.py)")
    if not os.access(o.fcp_python, os.X_OK):
        raise SystemExit(f"--fcp-python {o.fcp_python}: not an executable")
    only = [c.strip() for c in o.only.split(",") if c.strip()]
    bad = [c for c in only if c not in CHECKS]
    if bad:
        raise SystemExit(f"--only: unknown check(s) {bad}; choose from {', '.join(CHECKS)}")
    kinds = [k.strip() for k in (o.servers or ("gaitforge,reference" if o.reference else "gaitforge")).split(",")]
    if "reference" in kinds and not o.reference:
        raise SystemExit("--servers reference needs --reference [CMD]")
    logdir = Path(o.logs or tempfile.mkdtemp(prefix="fcp_interop-"))
    logdir.mkdir(parents=True, exist_ok=True)
    table = Table()
    results: dict = {}
    t0 = time.monotonic()
    started = datetime.datetime.now().isoformat(timespec="seconds")
    try:
        for check in [c for c in CHECKS if c in only]:
            for kind in kinds:
                try:
                    results.setdefault(check, {})[kind] = RUNNERS[check](kind, logdir, table)
                except (RuntimeError, OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
                    results.setdefault(check, {})[kind] = {"error": f"{type(exc).__name__}: {exc}"}
                    table.put(check, "(bench error)", kind, "FAIL", f"{type(exc).__name__}: {exc}"[:200])
                    _log(f"  {check} on {kind}: {type(exc).__name__}: {exc}")
                if o.json:
                    _write_json(o, kinds, table, results, started, t0)
    finally:
        _stop_everything()
    print()
    print(f"FC Portugal interop, {started} (load average before: {LOAD0:.1f}); gaitforge: {o.gaitforge}")
    if "reference" in kinds:
        print(f"reference: {o.reference}")
    print()
    print(table.markdown(kinds))
    print()
    print(f"wall time {time.monotonic() - t0:.0f} s; logs in {logdir}")
    if o.json:
        _write_json(o, kinds, table, results, started, t0)
        print(f"json: {o.json}")
    return 0 if all(st != "FAIL" for r in table.rows for st, _ in r.cells.values()) else 1


def _write_json(o, kinds, table: Table, results: dict, started: str, t0: float) -> None:
    doc = {"started": started, "wall_s": time.monotonic() - t0, "argv": sys.argv, "servers": kinds,
           "gaitforge": o.gaitforge, "reference": o.reference, "load_before": LOAD0,
           "rows": [{"check": r.check, "label": r.label,
                     "cells": {k: {"status": st, "text": tx} for k, (st, tx) in r.cells.items()}} for r in table.rows],
           "results": results}
    Path(o.json).write_text(json.dumps(doc, indent=2, default=str))


def _table_from(paths: list[str]) -> int:
    """Print one table from the JSON files of earlier runs (rows in check order, later files win)."""
    table = Table()
    kinds: list[str] = []
    for path in paths:
        doc = json.loads(Path(path).read_text())
        for k in doc["servers"]:
            if k not in kinds:
                kinds.append(k)
        for r in doc["rows"]:
            for k, c in r["cells"].items():
                table.put(r["check"], r["label"], k, c["status"], c["text"])
        print(f"{path}: started {doc['started']}, {doc['wall_s']:.0f} s, load {doc['load_before']:.1f}: "
              + " ".join(shlex.quote(a) for a in doc["argv"][1:]))
    table.rows.sort(key=lambda r: CHECKS.index(r.check))
    print()
    print(table.markdown(kinds))
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    gf_py = REPO / ".venv" / "bin" / "python"
    gf_py = str(gf_py) if gf_py.exists() else sys.executable
    ap.add_argument("--only", default=",".join(CHECKS), help=f"checks to run, comma-separated ({', '.join(CHECKS)})")
    ap.add_argument("--servers", default=None,
                    help="gaitforge,reference (default: gaitforge, plus reference when --reference is given)")
    ap.add_argument("--reference", nargs="?", const=DEFAULT_REFERENCE, default=None, metavar="CMD",
                    help="reference server command with {agent_port} {monitor_port}, SIGKILLed when done "
                         f"(--reference alone: {DEFAULT_REFERENCE})")
    ap.add_argument("--reference-bin", default="/work/ref/bin-rcss",
                    help="folder with the reference rcssserver3d/simspark shims for FCP's gyms")
    ap.add_argument("--gaitforge", metavar="CMD",
                    default=f"{shlex.quote(gf_py)} -m server --profile rcssserver3d "
                            "--agent-port {agent_port} --monitor-port {monitor_port}",
                    help="gaitforge server command (run in the repo root)")
    ap.add_argument("--gaitforge-bin", default=str(REPO / ".venv" / "bin" / "gaitforge-server"),
                    help="gaitforge-server executable, run as rcssserver3d / simspark for FCP's gyms")
    ap.add_argument("--gaitforge-python", default=gf_py, help="python for gaitforge's agent (gf_agent)")
    ap.add_argument("--fcp", default="/work/ref/fcp", help="FCPCodebase root")
    ap.add_argument("--fcp-python", default="/work/ref/fcp-venv/bin/python", help="FCP's venv python")
    ap.add_argument("--types", default="0,1,2,3,4", help="robot types of the single-agent walk")
    ap.add_argument("--playon-s", type=float, default=60.0, help="game seconds of PlayOn (full_team, start_sh)")
    ap.add_argument("--team-runs", type=int, default=1, help="games per team check and server (rows #1, #2, ...)")
    ap.add_argument("--join-timeout", type=float, default=600.0, help="wall s for 11 agents to join")
    ap.add_argument("--formation-timeout", type=float, default=120.0,
                    help="wall s to wait for the formation before kicking off anyway")
    ap.add_argument("--game-timeout", type=float, default=1800.0, help="wall s for the PlayOn time")
    ap.add_argument("--kickoff-limit-s", type=float, default=60.0,
                    help="game s in KickOff after which the game counts as stuck")
    ap.add_argument("--stall-s", type=float, default=90.0,
                    help="no monitor message for this long (wall s) = the simulation stopped")
    ap.add_argument("--fall-limit-s", type=float, default=5400.0, help="wall s limit of the Fall training")
    ap.add_argument("--basic-run-s", type=float, default=1800.0, help="wall s of Basic_Run training")
    ap.add_argument("--gym-test-s", type=float, default=60.0, help="wall s of FCP's gym test after its 1st episode")
    ap.add_argument("--gym-model", default=None, metavar="DIR",
                    help="FCP Fall model folder (with last_model.zip) for gym_test (default: this run's fall)")
    ap.add_argument("--gym-startup-timeout", type=float, default=180.0, help="wall s until a gym runs")
    ap.add_argument("--walk-distance", type=float, default=15.0)
    ap.add_argument("--walk-trials", type=int, default=3)
    ap.add_argument("--walk-timeout", type=float, default=900.0, help="wall s limit of walk_test")
    ap.add_argument("--startup-timeout", type=float, default=30.0, help="wall s until a server listens")
    ap.add_argument("--logs", default=None, help="folder for every log (default: a temp folder)")
    ap.add_argument("--json", default=None, help="write the table and all results here (after every check)")
    ap.add_argument("--table-from", nargs="+", default=None, metavar="JSON",
                    help="run nothing: print one table from these --json files of earlier runs")
    return ap


OPTS = argparse.Namespace()
TOKEN = uuid.uuid4().hex
LOAD0 = 0.0


def main() -> int:
    global OPTS, LOAD0
    OPTS = _parser().parse_args()
    if OPTS.table_from:
        return _table_from(OPTS.table_from)
    LOAD0 = os.getloadavg()[0]
    os.environ[gym.TAG_VAR] = TOKEN  # every descendant carries it: found and killed at the end
    gym._become_subreaper()
    return run_stoppable("fcp_interop", _main, _stop_everything)


if __name__ == "__main__":
    sys.exit(main())
