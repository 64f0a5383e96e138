"""Real-time robustness (issue #11 item 5): bench/realtime_walk.py's measurements, and the walk under timing faults.

The walk does not survive real time on a busy machine yet: the tuned gaits step every 2-4
cycles, and one cycle on stale velocities at some phases is enough to fall (docs/walk_engine.md,
"Real time"). The engine now makes up a step run on old commands (servo_late_catchup), which halves
those falls in the emulation but does not end them: the two walk tests stay xfail.
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from agent_client.perception import GroundTruth, Perception
from bench import realtime_walk as bench

UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


class _Agent:
    def __init__(self) -> None:
        self.commands: list[tuple[float, float, float]] = []

    def set_command(self, vx: float, vy: float, turn: float) -> None:
        self.commands.append((vx, vy, turn))


def _perception(t_s: float, x_m: float, z_m: float = 0.33, quat: np.ndarray = UPRIGHT) -> Perception:
    return Perception(time_s=t_s, ground_truth=GroundTruth(torso_pos_m=np.array([x_m, 0.0, z_m]), torso_quat_xyzw=quat))


@pytest.mark.fast
def test_watch_counts_missed_cycles_from_server_time_gaps() -> None:
    watch, agent = bench.WalkWatch(walk_s=10.0, command=(1.0, 0.0, 0.0)), _Agent()
    assert watch(agent, _perception(0.0, 0.0))  # type: ignore[arg-type]
    assert watch(agent, _perception(bench.SETTLE_S, 0.0))  # type: ignore[arg-type]
    assert agent.commands == [(1.0, 0.0, 0.0)]  # the walk starts after the settle
    for t_s, x_m in ((1.02, 0.01), (1.06, 0.03), (1.08, 0.04), (1.14, 0.07)):  # gaps of 1, 2, 1, 3 cycles
        assert watch(agent, _perception(t_s, x_m))  # type: ignore[arg-type]
    assert watch.gaps == {1: 2, 2: 1, 3: 1}
    assert watch.answered == 4
    assert sum((g - 1) * n for g, n in watch.gaps.items()) == 3
    assert watch.distance_m == pytest.approx(0.07)
    assert watch.fell_at_s is None


@pytest.mark.fast
def test_watch_stops_at_a_fall_and_at_the_walk_time() -> None:
    watch, agent = bench.WalkWatch(walk_s=1.0, command=(1.0, 0.0, 0.0)), _Agent()
    watch(agent, _perception(0.0, 0.0))  # type: ignore[arg-type]
    watch(agent, _perception(1.0, 0.0))  # type: ignore[arg-type]
    assert not watch(agent, _perception(1.5, 0.2, z_m=0.1))  # type: ignore[arg-type]
    assert watch.fell_at_s == pytest.approx(0.5)
    timed = bench.WalkWatch(walk_s=1.0, command=(1.0, 0.0, 0.0))
    timed(agent, _perception(0.0, 0.0))  # type: ignore[arg-type]
    timed(agent, _perception(1.0, 0.0))  # type: ignore[arg-type]
    assert timed(agent, _perception(1.98, 0.5))  # type: ignore[arg-type]
    assert not timed(agent, _perception(2.0, 0.5))  # type: ignore[arg-type]
    assert timed.fell_at_s is None


@pytest.mark.fast
def test_answer_queue_acts_two_steps_on_and_a_late_answer_is_overwritten() -> None:
    # The emulated server path shared by bench/tune_walk.py's fitness and the --emulate bench.
    answers = bench.AnswerQueue()
    answers.send(0, {"he1": 1.0})
    assert answers.arrived(1) is None
    assert answers.arrived(2) == {"he1": 1.0}  # the answer to the perception after step 0 acts in step 2
    answers.send(1, {"he1": 2.0}, late=True)
    answers.send(2, {"he1": 3.0})
    assert answers.arrived(3) is None  # step 3 runs on the sticky velocities of step 2
    assert answers.arrived(4) == {"he1": 3.0}  # both arrived by step 4: the newer one overwrote the late one
    assert answers.arrived(5) is None


@pytest.mark.xfail(strict=True, reason="the tuned gait (2-4 cycles per step) falls when 5 % of its answers come "
                                       "one step late, the late-step catch-up on too (bench/realtime_walk.py "
                                       "--emulate); to re-tune with timing faults")
def test_emulated_late_answers_do_not_make_the_walk_fall() -> None:
    with bench.World() as world:
        world.add_robot(0, (0.0, 0.0, bench.BEAM_TORSO_HEIGHT_M), -90.0)
        bench.emulated_trial(world, 0, 1.0, np.random.default_rng(0), 0.0, 0.0)
        fell_at, _ = bench.emulated_trial(world, 0, 10.0, np.random.default_rng(0), late_p=0.05, skip_p=0.0)
    assert fell_at is None, f"fell {fell_at:.2f} s into the walk"


@pytest.mark.xfail(strict=False, reason="real time next to CPU hogs: 4 of 51 60-s trials with 2 hogs fell on "
                                        "2026-12-18 (2 of the last 20, --trials 20 --seed 50), each after a "
                                        "late answer; 3 hogs make them more often "
                                        "(bench/realtime_walk.py); the gait is not tuned for late answers yet")
def test_real_time_walk_next_to_hogs_does_not_fall() -> None:
    args = argparse.Namespace(type=0, params=None, seed=0, hogs=2, seconds=20.0)
    result = bench.run_trial(0, args)
    # What the test exercises: the hogs really competed for the cores (else a pass would prove nothing).
    assert result.hog_cpu_s >= 0.5 * args.hogs * 0.25 * result.walked_s, \
        f"the hogs got only {result.hog_cpu_s:.1f} s CPU in {result.walked_s:.0f} s: they did not bite"
    assert not result.fell, (f"fell {result.fell_at_s:.1f} s into the walk, {result.missed_cycles} cycles missed, "
                             f"{result.stale_steps} steps on old commands")
