"""``python -m experiments.evaluate RUN --distance 15 --trials 100 [--json PATH]``: Table 2 and gait traces.

For a **parameter-set run** (the gait-parameter task; the run folder holds
``best_params.toml``) the trials are ``agent_client.walk_test``'s straight walk:
a fresh robot per trial on a local server (sync, no real time, ground truth,
SimSpark's seeded beam noise) walking ``--distance`` metres along +x with a
heading hold. ``--baseline`` adds the same trials with the default parameter
file the search started from (``RUN/default_params.toml``, kept by the trainer;
the engine's current default for older runs), so the rows compare best vs default.

For a **policy run** (the per-cycle task) the policy (the best episode's weights, ``RUN/best.pt``,
which is all a committed winner folder ``results/<algorithm>`` holds; ``--policy last``: the last
checkpoint's) drives one robot of the run's env until it
covered ``--distance`` metres along its start heading (ground truth from the
worker's ``GetState``), fell, or timed out; ``--baseline`` adds the same walk
with zero offsets (the walk engine alone for ``base = "walk"``). Trial ``k`` resets
the env with seed ``--seed + k``, so the task's start noise (``reset_noise_deg``) differs
from trial to trial and repeats run to run. Trials that do not reach
the distance are summarized below the table (distance covered, time walked).

Besides the table (stdout, and ``--json``; default ``RUN/eval/table.json``) it
writes PNG traces of one extra walk to ``RUN/eval/``, like the paper's figures:
``hip_angle.png`` (Fig. 8: hip pitch joint angles), ``com_sway.png`` (Fig. 9: the
CoM minus the midpoint between the feet, lateral and forward) and ``zmp.png``
(Fig. 12: the ZMP, from the foot pressure sensors, inside the feet's support
polygons), plus the per-cycle ``trace.csv`` they are drawn from.

``--video FILE`` (gait-parameter runs): one more walk each of the best and the
default parameters, recorded as game logs and rendered side by side into an
MP4 or GIF (experiments/walk_video.py, viewer/video.py).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.cli import EXIT_OK, add_verbose_flag, run_command, setup_logging, usage_error
from experiments.run_folder import RunFolder, RunFolderError
from nao.cop import CONTACT_FORCE_N, centre_of_pressure_m, foot_pressure
from nao.model import CYCLE_S
from nao.spatial import HEADING_OF_ZERO_YAW_RAD, heading_rad, model_yaw_rad, rot_z

log = logging.getLogger("experiments.evaluate")
#: Hip pitch perceptors (right, left): lj3 of each leg (lj1 yaw-pitch, lj2 roll, lj3 pitch).
HIP_PITCH = ("rlj3", "llj3")


# --- Table 2 -------------------------------------------------------------------------------------


@dataclass
class Table2Row:
    """One row of the paper's Table 2 (time and speed over the trials that reached the distance)."""

    label: str
    distance_m: float
    trials: int
    reached: int
    falls: int
    time_s: dict[str, float | None]
    speed_mps: dict[str, float | None]
    extra: dict[str, Any] = field(default_factory=dict)


def row_from_summary(label: str, distance_m: float, summary: dict[str, Any], **extra: Any) -> Table2Row:
    """A :class:`Table2Row` from ``agent_client.walk_test.summarize``'s dict."""
    return Table2Row(label, distance_m, summary["trials"], summary["reached"], summary["falls"],
                     dict(summary["time_s"]), dict(summary["speed_mps"]), dict(extra))


def _f(v: float | None, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def format_walk_notes(rows: Sequence[Table2Row]) -> str:
    """One line per policy row whose trials did not all reach the distance: how far and how long they walked."""
    lines = []
    for r in rows:
        trials = r.extra.get("trials") if isinstance(r.extra, dict) else None
        if not trials or all(t.get("reached") for t in trials):
            continue
        covered = [float(t["covered_m"]) for t in trials]
        walked = [float(t["walked_s"]) for t in trials]
        line = (f"{r.label}: covered {np.mean(covered):.2f} m (min {min(covered):.2f}, max {max(covered):.2f}) "
                f"in {np.mean(walked):.2f} s on average before "
                f"{'falling' if any(t.get('fell') for t in trials) else 'the timeout'}")
        at = [t.get("covered_at_horizon_m") for t in trials]
        if at and all(v is not None for v in at):
            h = float(trials[0]["horizon_s"])
            line += f"; {np.mean(at):.2f} m after {h:g} s (the training episode length: {np.mean(at) / h:.3f} m/s)"
        lines.append(line)
    return "\n".join(lines)


def format_table2(rows: Sequence[Table2Row]) -> str:
    """Table 2 as text: one line per row (time avg/max/min s, speed avg/max/min m/s, falls)."""
    width = max([len("Algorithm"), *(len(r.label) for r in rows)])
    head = (f"{'Algorithm':<{width}}  {'Distance':>8}  {'Time (s)':^22}  {'Speed (m/s)':^20}  {'Falls':>7}  "
            f"{'Reached':>7}")
    sub = (f"{'':<{width}}  {'(m)':>8}  {'avg':>6} {'max':>7} {'min':>7}  {'avg':>6} {'max':>6} {'min':>6}  "
           f"{'':>7}  {'':>7}")
    lines = [head, sub]
    for r in rows:
        t, s = r.time_s, r.speed_mps
        lines.append(
            f"{r.label:<{width}}  {r.distance_m:>8g}  {_f(t['avg'], '.2f'):>6} {_f(t['max'], '.2f'):>7} "
            f"{_f(t['min'], '.2f'):>7}  {_f(s['avg'], '.3f'):>6} {_f(s['max'], '.3f'):>6} {_f(s['min'], '.3f'):>6}  "
            f"{r.falls:>3}/{r.trials:<3}  {r.reached:>3}/{r.trials:<3}")
    return "\n".join(lines)


# --- parameter sets: agent_client.walk_test ------------------------------------------------------


def walk_test_params(params_path: str | None, *, distance_m: float, trials: int, seed: int,
                     robot_type: int = 0, timeout_s: float | None = None,
                     host: str | None = None, port: int = 3100) -> tuple[list[Any], dict[str, Any]]:
    """``trials`` straight walks with a parameter file (None: the engine default); (trials, summary)."""
    from agent_client.walk_test import WalkTestConfig, run_walk_test

    cfg = WalkTestConfig(robot_type=robot_type, distance_m=distance_m, trials=trials, params_path=params_path,
                         seed=seed, host=host, port=port,
                         timeout_s=timeout_s if timeout_s is not None else max(60.0, 12.0 * distance_m))
    done: list[Any] = []
    run_walk_test(cfg, done)
    from agent_client.walk_test import summarize

    return done, summarize(done)


def default_params_path() -> str:
    """The engine's default parameter file (walk_engine/params/default.toml)."""
    from importlib import resources

    return str(resources.files("walk_engine") / "params" / "default.toml")


# --- traces --------------------------------------------------------------------------------------


@dataclass
class TraceSample:
    """One cycle of a traced walk; positions in the field frame, m; angles deg."""

    time_s: float
    hip_pitch_r_deg: float
    hip_pitch_l_deg: float
    com_m: np.ndarray  # (3,)
    left_foot_m: np.ndarray  # (3,)
    right_foot_m: np.ndarray  # (3,)
    heading_deg: float  # direction the robot faces, 0 = +x
    zmp_m: np.ndarray  # (2,) x, y; NaN when no foot touches
    left_force_n: float
    right_force_n: float


def make_sample(time_s: float, joint_deg: Mapping[str, float], com_m: Any, left_foot_m: Any, right_foot_m: Any,
                torso_quat_xyzw: Any, feet: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> TraceSample | None:
    """A :class:`TraceSample` from ground truth (field frame) and foot pressure readings.

    ``feet``: FRP name ("lf", "rf", and the toes "lf1", "rf1" of type 4) -> (contact point m (3,),
    force N (3,)) in that body's frame, for the bodies touching the ground. The ZMP is their
    centre of pressure (:func:`nao.cop.centre_of_pressure_m`, the reward's formula too); the foot
    forces include the toes. None without ground truth.
    """
    com, lf, rf, quat = (np.asarray(v, dtype=float) if v is not None else None
                         for v in (com_m, left_foot_m, right_foot_m, torso_quat_xyzw))
    if com is None or lf is None or rf is None or quat is None:
        return None
    if not all(np.all(np.isfinite(v)) for v in (com, lf, rf, quat)):
        return None
    cop_local, force = foot_pressure(feet)
    zmp = centre_of_pressure_m(np.stack([lf, rf]), cop_local, force, model_yaw_rad(quat))
    return TraceSample(
        time_s=time_s, hip_pitch_r_deg=float(joint_deg.get(HIP_PITCH[0], math.nan)),
        hip_pitch_l_deg=float(joint_deg.get(HIP_PITCH[1], math.nan)), com_m=com, left_foot_m=lf, right_foot_m=rf,
        heading_deg=math.degrees(heading_rad(quat)), zmp_m=zmp[:2] if zmp is not None else np.full(2, math.nan),
        left_force_n=float(force[0]), right_force_n=float(force[1]),
    )


def sample_from_perception(perception: Any, time_s: float) -> TraceSample | None:
    """:func:`make_sample` from an agent perception (server ``--ground-truth``)."""
    gt = perception.ground_truth
    if gt is None:
        return None
    feet = {name: (fp.center_m, fp.force_n) for name, fp in perception.foot_pressure.items()}
    return make_sample(time_s, perception.joint_deg, gt.com_m, gt.left_foot_m, gt.right_foot_m, gt.torso_quat_xyzw,
                       feet)


def sample_from_worker_state(state: Mapping[str, Any], joint_names: Sequence[str], frp_names: Sequence[str],
                             time_s: float) -> TraceSample | None:
    """:func:`make_sample` from an agent worker's state (``GetState``, :class:`control_protocol.types.WorkerState`)."""
    joints = dict(zip(joint_names, np.asarray(state["joint_deg"], dtype=float).tolist()))
    centers = np.asarray(state.get("frp_center_m", np.zeros((0, 3))), dtype=float)
    forces = np.asarray(state.get("frp_force_n", np.zeros((0, 3))), dtype=float)
    contact = np.asarray(state.get("frp_contact", np.zeros(0, bool)), dtype=bool)
    feet = {n: (centers[k], forces[k]) for k, n in enumerate(frp_names) if k < len(contact) and contact[k]}
    return make_sample(time_s, joints, state.get("com_m"), state.get("left_foot_m"), state.get("right_foot_m"),
                       state.get("torso_quat_xyzw"), feet)


def trace_params_walk(params_path: str | None, *, walk_s: float, seed: int, robot_type: int = 0,
                      settle_s: float = 1.0) -> list[TraceSample]:
    """One straight walk of ``walk_s`` simulated seconds with a parameter file, sampled every cycle.

    Its own local server (ground truth on, no beam noise); the agent is the real
    one over TCP with the walk test's heading hold (turn = -heading_rad).
    """
    from agent_client.agent import AgentConfig, NaoAgent
    from agent_client.local_server import LocalServer

    samples: list[TraceSample] = []
    with LocalServer(sync=True, real_time=False, seed=seed, extra_args=["--ground-truth", "--no-beam-noise"]) as srv:
        agent = NaoAgent(AgentConfig(host=srv.host, port=srv.agent_port, team="Trace", robot_type=robot_type,
                                     params_path=params_path, beam=(-14.0, -3.0, 0.0), recv_timeout_s=60.0))
        agent.connect()
        try:
            agent.handshake()
            for _ in range(round(settle_s / CYCLE_S)):
                agent.act(agent.receive())
            agent.set_command(1.0, 0.0, 0.0)
            for k in range(round(walk_s / CYCLE_S)):
                perception = agent.receive()
                sample = sample_from_perception(perception, k * CYCLE_S)
                if sample is not None:
                    samples.append(sample)
                    if sample.com_m[2] < 0.15:  # fallen: the rest of the trace says nothing
                        break
                    agent.set_command(1.0, 0.0, max(-1.0, min(1.0, -math.radians(sample.heading_deg))))
                agent.act(perception)
        finally:
            agent.close()
    return samples


def write_trace_csv(samples: Sequence[TraceSample], path: Path) -> Path:
    cols = ["time_s", "hip_pitch_r_deg", "hip_pitch_l_deg", "com_x_m", "com_y_m", "com_z_m", "lf_x_m", "lf_y_m",
            "rf_x_m", "rf_y_m", "heading_deg", "zmp_x_m", "zmp_y_m", "lf_force_n", "rf_force_n"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for s in samples:
            w.writerow([f"{v:.4f}" for v in (s.time_s, s.hip_pitch_r_deg, s.hip_pitch_l_deg, *s.com_m,
                                              *s.left_foot_m[:2], *s.right_foot_m[:2], s.heading_deg, *s.zmp_m,
                                              s.left_force_n, s.right_force_n)])
    return path


def com_sway_m(samples: Sequence[TraceSample]) -> tuple[np.ndarray, np.ndarray]:
    """The paper's x_f = c - (foot_R + foot_L) / 2, split into (lateral, forward) in the robot's heading frame.

    Returns two arrays of shape (len(samples),), m; lateral is positive to the robot's left.
    """
    lateral, forward = [], []
    for s in samples:
        d = s.com_m[:2] - 0.5 * (s.left_foot_m[:2] + s.right_foot_m[:2])
        h = math.radians(s.heading_deg)
        forward.append(d[0] * math.cos(h) + d[1] * math.sin(h))
        lateral.append(-d[0] * math.sin(h) + d[1] * math.cos(h))
    return np.array(lateral), np.array(forward)


def plot_traces(traces: Mapping[str, Sequence[TraceSample]], out_dir: Path, *, window_s: float = 4.0,
                robot_type: int = 0) -> list[Path]:
    """hip_angle.png, com_sway.png, zmp.png for one or more labelled traces (first ``window_s`` s of walking)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from nao.model import nao_model

    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        paths.append(out_dir / name)
        fig.savefig(paths[-1])
        plt.close(fig)
    cut = {k: [s for s in v if s.time_s <= window_s] for k, v in traces.items()}

    fig, ax = plt.subplots(figsize=(7.5, 4), dpi=110)
    for k, (label, samples) in enumerate(cut.items()):
        t = [s.time_s for s in samples]
        ax.plot(t, [s.hip_pitch_r_deg for s in samples], "-", color=f"C{k}", label=f"{label}: right hip pitch")
        ax.plot(t, [s.hip_pitch_l_deg for s in samples], "--", color=f"C{k}", label=f"{label}: left hip pitch")
    ax.set(xlabel="time walking (s)", ylabel="hip pitch angle (deg)", title="Hip joint angle (cf. paper Fig. 8)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save(fig, "hip_angle.png")

    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5), dpi=110, sharex=True)
    for k, (label, samples) in enumerate(cut.items()):
        lateral, forward = com_sway_m(samples)
        t = [s.time_s for s in samples]
        axes[0].plot(t, 100 * lateral, color=f"C{k}", label=f"{label} (range {100 * np.ptp(lateral):.1f} cm)"
                     if len(lateral) else label)
        axes[1].plot(t, 100 * forward, color=f"C{k}", label=label)
    axes[0].set(ylabel="lateral x_f (cm)", title="CoM minus feet midpoint (cf. paper Fig. 9)")
    axes[1].set(xlabel="time walking (s)", ylabel="forward (cm)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    save(fig, "com_sway.png")

    foot = next(b for b in nao_model(robot_type).bodies if b.name == "lfoot")
    half_w, half_l = foot.size_m[0] / 2, foot.size_m[1] / 2
    fig, axes = plt.subplots(len(cut), 1, figsize=(8, 2.6 * len(cut)), dpi=110, squeeze=False)
    # Two seconds of steady walking: enough steps to see the pattern, few enough to read it.
    steady = {k: [s for s in v if 1.0 <= s.time_s <= 3.0] or list(v) for k, v in traces.items()}
    for k, (label, samples) in enumerate(steady.items()):
        ax = axes[k][0]
        last_drawn: dict[str, np.ndarray] = {}
        for s in samples:
            rot = rot_z(math.radians(s.heading_deg) - HEADING_OF_ZERO_YAW_RAD)[:2, :2]
            for name, pos, fz in (("l", s.left_foot_m, s.left_force_n), ("r", s.right_foot_m, s.right_force_n)):
                if fz < CONTACT_FORCE_N:
                    continue
                prev = last_drawn.get(name)
                if prev is not None and np.linalg.norm(prev - pos[:2]) < 0.02:
                    continue
                last_drawn[name] = pos[:2].copy()
                corners = np.array([[-half_w, -half_l], [half_w, -half_l], [half_w, half_l], [-half_w, half_l]])
                ax.add_patch(Polygon(pos[:2] + corners @ rot.T, closed=True, fill=False,
                                     edgecolor="C0" if name == "l" else "C1", lw=0.8))
        zmp = np.array([s.zmp_m for s in samples]) if samples else np.zeros((0, 2))
        if len(zmp):
            ax.plot(zmp[:, 0], zmp[:, 1], "-", color="C3", lw=1, label="ZMP (centre of pressure)")
            com = np.array([s.com_m[:2] for s in samples])
            ax.plot(com[:, 0], com[:, 1], ":", color="k", lw=0.8, label="CoM (ground projection)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set(xlabel="field x (m)", ylabel="field y (m)", title=f"{label}: ZMP in the support polygons (cf. Fig. 12)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    save(fig, "zmp.png")
    return paths


# --- policies: the per-cycle task ----------------------------------------------------------------


def evaluate_policy_run(run: RunFolder, *, distance_m: float, trials: int, seed: int, timeout_s: float,
                        which: str = "best", baseline: bool = False
                        ) -> tuple[list[Table2Row], dict[str, list[TraceSample]]]:
    """Table 2 for ``run``'s policy (``which``: "best" episode's weights or the "last" checkpoint), one robot.

    With ``baseline`` a second row: the same env with zero offsets (the base pose alone, i.e.
    the walk engine for ``base = "walk"``). Returns the rows and one trace per row.

    The env is the run's own (settings included) with its time limit raised to ``timeout_s``;
    distance and traces come from the worker's raw state (``GetState``, ground truth). Needs
    ``RUN/best.pt`` for "best" and the checkpoint for "last" (:func:`policy_to_evaluate`).
    """
    from experiments.config import apply_overrides, build_algo_config, validate
    from experiments.train import algorithm_class, build_env

    best_policy = policy_to_evaluate(run, which)  # refuses before any server starts
    doc = run.read_config_doc()
    for key in ("workers", "servers", "backend", "address"):  # evaluation runs its own local robot
        doc.get("env", {}).pop(key, None)
    cfg = validate(doc, str(run.config_path))
    cycles_per_step = int(cfg.env.settings.get("cycles_per_step", 1))
    # The training episodes' length (the task's default time limit unless the run set one), s.
    from gym_bridge import TASKS

    train_steps = int(cfg.env.settings.get("max_episode_steps",
                                           getattr(TASKS[cfg.env.id][1](), "max_episode_steps", 0)))
    horizon_s = train_steps * cycles_per_step * CYCLE_S
    max_steps = int(math.ceil(timeout_s / (CYCLE_S * cycles_per_step))) + 1
    # Each trial resets with its own seed (the task's start noise); the server's seed is fixed.
    overrides = ["env.robots=1", f"env.settings.max_episode_steps={max_steps}", f"env.settings.server_seed={seed}"]
    cfg = validate(apply_overrides(doc, overrides, str(run.config_path)), str(run.config_path))
    cls = algorithm_class(cfg.algorithm)
    env = build_env(cfg, robots=1)
    try:
        if best_policy is not None:
            # A fresh algorithm for this one robot: the checkpoint's replay pools are per training robot.
            algo = cls(env, build_algo_config(cls.Config, cfg.algo, cfg.source, cfg.algorithm), cfg.train.seed)
            algo.load_policy_state(best_policy)
            label = f"{cfg.algorithm} (best episode)"
        else:
            try:
                algo = cls.load(run.checkpoint_path, env)
            except ValueError as exc:
                raise RunFolderError(f"{run.path}: the last checkpoint does not load into a one-robot env ({exc}); "
                                     "evaluate the best episode's policy (--policy best)") from None
            label = f"{cfg.algorithm} (last checkpoint)"
        policies = [(label, algo)] + ([("zero offsets (walk engine alone)", ZeroPolicy(env.action_space))]
                                      if baseline else [])
        rows, traces = [], {}
        for name, policy in policies:
            results: list[dict[str, Any]] = []
            for k in range(trials):
                res, samples = _policy_trial(policy, env, distance_m=distance_m, seed=seed + k, timeout_s=timeout_s,
                                             cycles_per_step=cycles_per_step, horizon_s=horizon_s)
                results.append(res)
                if k == 0:
                    traces[name] = samples
                log.info("%s, trial %d: %s", name, k + 1, res)
            done = [r for r in results if r["reached"]]
            times = [r["time_s"] for r in done]
            speeds = [distance_m / t for t in times if t > 0]
            rows.append(Table2Row(name, distance_m, trials, len(done), sum(r["fell"] for r in results),
                                  _stats(times), _stats(speeds), {"trials": results}))
    finally:
        env.close()
    return rows, traces


def policy_to_evaluate(run: RunFolder, which: str) -> dict[str, Any] | None:
    """The best episode's policy state from ``RUN/best.pt`` (``which="best"``), or None: load the last checkpoint.

    ``best.pt`` alone is enough for ``"best"`` (a committed winner folder, ``results/<algorithm>``, has no
    checkpoint); without a policy in it, ``"best"`` falls back to the last checkpoint as before. Raises
    :class:`RunFolderError` when the asked-for policy is not in the folder.
    """
    import torch

    if which not in ("best", "last"):
        raise RunFolderError(f"policy {which!r}: expected 'best' or 'last'")
    has_checkpoint = run.checkpoint_info() is not None
    if which == "best":
        best = torch.load(run.best_path, weights_only=True) if run.best_path.is_file() else {}
        policy = best.get("policy") if isinstance(best, dict) else None
        if policy is not None:
            return dict(policy)
        if not has_checkpoint:
            raise RunFolderError(f"{run.path}: nothing to evaluate: no best episode's policy ({run.best_path.name}) "
                                 f"and no checkpoint ({run.checkpoint_path.name} + {run.checkpoint_info_path.name})")
        log.warning("%s: %s holds no policy; evaluating the last checkpoint", run.path, run.best_path.name)
    elif not has_checkpoint:
        raise RunFolderError(f"{run.path}: no last checkpoint ({run.checkpoint_path.name} + "
                             f"{run.checkpoint_info_path.name}); --policy best evaluates {run.best_path.name}")
    return None


class ZeroPolicy:
    """The baseline of the per-cycle task: no offsets, so the robot walks with the base pose alone."""

    def __init__(self, action_space: Any) -> None:
        self.action = np.zeros(action_space.shape, dtype=action_space.dtype)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return self.action.copy()


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {"avg": None, "max": None, "min": None}
    return {"avg": float(np.mean(values)), "max": float(max(values)), "min": float(min(values))}


def _policy_trial(algo: Any, env: Any, *, distance_m: float, seed: int, timeout_s: float,
                  cycles_per_step: int, horizon_s: float = 0.0) -> tuple[dict[str, Any], list[TraceSample]]:
    """One walk of the policy from a reset until ``distance_m`` along the start heading, a fall or the timeout.

    Also records the distance at ``horizon_s`` (the training episodes' length): a policy is only
    trained for that long.
    """
    base = env.unwrapped
    obs, _info = env.reset(seed=seed)
    info = base.connect_info or {}
    joint_names, frp_names = list(info.get("joint_names", [])), list(info.get("frp_names", []))
    state = base.GetState()
    start = np.asarray(state["torso_pos_m"], dtype=float)
    if not np.all(np.isfinite(start)):
        raise RunFolderError("the worker sends no ground truth: its server needs --ground-truth")
    sample = sample_from_worker_state(state, joint_names, frp_names, 0.0)
    heading = math.radians(sample.heading_deg) if sample is not None else 0.0
    direction = np.array([math.cos(heading), math.sin(heading)])
    samples: list[TraceSample] = []
    covered, t_s, steps = 0.0, 0.0, 0
    at_horizon: float | None = None
    fell = reached = False
    while t_s < timeout_s:
        obs, _reward, terminated, truncated, _info = env.step(algo.predict(np.asarray(obs), deterministic=True))
        steps += 1
        t_s = steps * cycles_per_step * CYCLE_S
        state = base.GetState()
        pos = np.asarray(state["torso_pos_m"], dtype=float)
        covered = float((pos[:2] - start[:2]) @ direction)
        if at_horizon is None and horizon_s > 0 and t_s >= horizon_s - 1e-9:
            at_horizon = covered
        sample = sample_from_worker_state(state, joint_names, frp_names, t_s)
        if sample is not None:
            samples.append(sample)
        if covered >= distance_m:
            reached = True
            break
        if terminated:
            fell = True
            break
        if truncated:
            break
    return {"reached": reached, "fell": fell, "time_s": t_s if reached else None, "covered_m": covered,
            "walked_s": t_s, "horizon_s": horizon_s, "covered_at_horizon_m": at_horizon}, samples


# --- CLI -------------------------------------------------------------------------------------------


def evaluate_run(run_path: str | Path, *, distance_m: float = 15.0, trials: int = 100, seed: int = 0,
                 baseline: bool = False, traces: bool = True, trace_s: float = 6.0,
                 timeout_s: float | None = None, which: str = "best") -> tuple[list[Table2Row], list[Path]]:
    """Evaluate a run folder (see the module doc); returns the Table 2 rows and the files written."""
    run = RunFolder(run_path).require()
    doc = run.read_config_doc()
    label = str(doc.get("algorithm", "run"))
    robot_type = int(doc.get("env", {}).get("settings", {}).get("robot_type", 0))
    rows: list[Table2Row] = []
    files: list[Path] = []
    trace_sets: dict[str, list[TraceSample]] = {}
    if run.best_params_path.is_file():
        params = str(run.best_params_path)
        # The default the search started from (kept by the trainer), else the engine's current one.
        default = str(run.default_params_path) if run.default_params_path.is_file() else default_params_path()
        entries = [(f"{label} (best)", params)] + ([("default params", default)] if baseline else [])
        for name, path in entries:
            log.info("%s: %d trials of %g m with %s", name, trials, distance_m, path)
            _trials, summary = walk_test_params(path, distance_m=distance_m, trials=trials, seed=seed,
                                                robot_type=robot_type, timeout_s=timeout_s)
            rows.append(row_from_summary(name, distance_m, summary, params=path))
            if traces:
                trace_sets[name] = trace_params_walk(path, walk_s=trace_s, seed=seed, robot_type=robot_type)
    else:
        policy_rows, policy_traces = evaluate_policy_run(
            run, distance_m=distance_m, trials=trials, seed=seed, which=which, baseline=baseline,
            timeout_s=timeout_s if timeout_s is not None else 12.0 * distance_m)
        rows += policy_rows
        if traces:  # the policy trials' first walks, recorded anyway
            trace_sets.update({k: v for k, v in policy_traces.items() if v})
    if trace_sets:
        run.eval_dir.mkdir(exist_ok=True)
        for name, samples in trace_sets.items():
            safe = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")
            files.append(write_trace_csv(samples, run.eval_dir / f"trace_{safe}.csv"))
        files += plot_traces(trace_sets, run.eval_dir, robot_type=robot_type)
    return rows, files


def rows_to_json(rows: Sequence[Table2Row]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.evaluate", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("run", metavar="RUN", help="run folder written by experiments.train")
    ap.add_argument("--distance", type=float, default=15.0, help="metres to walk (default %(default)s)")
    ap.add_argument("--trials", type=int, default=100, help="trials per row (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the evaluation server/env (default %(default)s)")
    ap.add_argument("--baseline", action="store_true",
                    help="also the default parameters (parameter sets) or zero offsets (per-cycle policies)")
    ap.add_argument("--timeout-s", type=float, default=None, help="simulated seconds per trial (default 12 x distance)")
    ap.add_argument("--policy", choices=("best", "last"), default="best",
                    help="policy runs: the best episode's weights or the last checkpoint's (default %(default)s)")
    ap.add_argument("--no-traces", action="store_true", help="skip the traced walk and its PNGs")
    ap.add_argument("--json", metavar="PATH", help="write the rows here (default RUN/eval/table.json)")
    ap.add_argument("--video", metavar="FILE",
                    help="also record one walk of the best and one of the default parameters (gait-parameter runs) "
                         "and render them side by side to FILE (.mp4 or .gif; experiments/walk_video.py)")
    add_verbose_flag(ap)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1 or not (math.isfinite(args.distance) and args.distance > 0):
        return usage_error("--trials must be >= 1 and --distance a positive number of metres")
    setup_logging(args.verbose)
    return run_command(lambda: _evaluate(args), usage_errors=(RunFolderError,),
                       interrupted="evaluation interrupted (servers stopped)", failed="evaluation failed")


def _evaluate(args: argparse.Namespace) -> int:
    """The CLI's work: the table (and video), printed and written (see the module doc)."""
    if args.video:  # refuse before the long evaluation, not after
        from experiments.walk_video import check_video_path, run_walk_entries
        from viewer.video import VideoError

        try:
            run_walk_entries(RunFolder(args.run).require())
            check_video_path(args.video)
        except VideoError as exc:
            return usage_error(exc)
    rows, files = evaluate_run(args.run, distance_m=args.distance, trials=args.trials, seed=args.seed,
                               baseline=args.baseline, traces=not args.no_traces, timeout_s=args.timeout_s,
                               which=args.policy)
    if args.video:
        from experiments.walk_video import video_of_run

        walks, stats = video_of_run(args.run, args.video, distance_m=args.distance, seed=args.seed,
                                    timeout_s=args.timeout_s)
        files += [stats.path, *(w.log_path for w in walks)]
        print(stats.summary(), file=sys.stderr)
    print(format_table2(rows))
    notes = format_walk_notes(rows)
    if notes:
        print(notes)
    out = Path(args.json) if args.json else RunFolder(args.run).eval_dir / "table.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows_to_json(rows), "files": [str(p) for p in files]}, indent=2,
                              default=str) + "\n")
    for p in files:
        print(f"wrote {p}", file=sys.stderr)
    print(f"wrote {out}", file=sys.stderr)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
