"""Get-up: notice a fall from the robot's own IMU, and stand a lying Nao up again by keyframes.

Everything here reads only what the agent perceives: the accelerometer (ACC, specific force in
the torso frame, about +9.81 m/s^2 on z when upright) and the gyro (GYR, deg/s). At rest the
ACC vector points "up" in torso coordinates, so its direction tells the posture:

===============  ======================  ==========================================
posture          ACC direction (torso)   meaning
===============  ======================  ==========================================
``UPRIGHT``      +z                      torso tilt under :data:`FALL_TILT_DEG`
``FACE_DOWN``    -y                      chest on the ground (fell forward)
``FACE_UP``      +y                      back on the ground (fell backward)
``RIGHT_SIDE``   -x                      lying on the right side
``LEFT_SIDE``    +x                      lying on the left side
===============  ======================  ==========================================

A motion is a :class:`Motion`: keyframes written as a text table (one row per keyframe, the
time to reach it in s, then joint angles in deg for the right side; the left side is its mirror
image, see :data:`MIRRORED`). :class:`KeyframePlayer` interpolates the targets linearly from
where the joints were when each keyframe started, and the servo is the walk engine's
(:func:`walk_engine.servo.servo_velocities`, joint velocity = gain * (target - measured), clamped
to each joint's speed limit).

:class:`GetUp` is the whole behaviour, one call per cycle: watch for a fall; once fallen, relax
into a lying pose until still, pick the motion for the posture (a side roll first when lying on a
side), play it, then check that the robot is upright and still; if not, start over (a retry).
:class:`agent_client.agent.NaoAgent` runs it when ``AgentConfig.get_up`` is on and hands control
back to the walk engine when it reports :attr:`GetUpState.DONE`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np

from nao.model import CYCLE_S, GRAVITY_MPS2, nao_model
from walk_engine.servo import servo_velocities

#: Torso tilt beyond which the robot counts as fallen, deg (the angle between the ACC vector and torso z).
FALL_TILT_DEG = 60.0
#: Tilt under which a finished get-up counts as standing, deg.
UPRIGHT_TILT_DEG = 25.0
#: Cycles the tilt must stay beyond :data:`FALL_TILT_DEG` before the get-up starts (a stumble that
#: recovers within 0.1 s is not a fall).
FALL_CONFIRM_CYCLES = 5
#: ACC readings further than this from 1 g are impacts, not gravity: ignored for the posture, m/s^2.
#: Wider than the walk's tilt gate (agent_client.agent.ACC_GATE_MPS2, 2): a lying robot whose limbs
#: hit the ground reads 1 g +- 2 to 3 m/s^2 for many cycles, and the posture needs only the rough
#: direction (a 3 m/s^2 error tilts it by at most 18 deg), not the walk's fine tilt.
ACC_GATE_MPS2 = 3.0
#: "Still": the largest gyro component under this, deg/s.
STILL_GYRO_DPS = 30.0
#: Cycles of stillness that end the settle phase and confirm a stand.
STILL_CYCLES = 5
#: Longest settle before a motion starts anyway (a robot that rocks on its back), s.
SETTLE_MAX_S = 1.0
#: Longest wait after a motion for the robot to be upright and still, s; then the walk takes over
#: (or, lying again, a retry).
VERIFY_MAX_S = 1.0
#: Low-pass time constants of the gravity direction (carried through rotations by the gyro), s: short
#: while the gyro is still (ACC is then mostly gravity), long while the torso turns (ACC then also
#: reads the torso's own acceleration: a robot rocking on its feet reads 10-15 deg too far forward
#: through the short one).
GRAVITY_FILTER_STILL_S = 0.06
GRAVITY_FILTER_MOVING_S = 0.3
#: Servo P gain of the get-up motions, rad/s per degree of error (the walk uses 0.15; get-ups need to
#: follow fast keyframes, so stiffer, still clamped to each joint's speed limit).
GETUP_GAIN = 0.5

#: Joints whose left angle is minus the right angle in a mirror-symmetric pose (roll and yaw axes);
#: the others (pitch axes and the 45-degree hip yaw-pitch) take the same angle on both sides.
MIRRORED = frozenset({"lj2", "lj6", "aj2", "aj3", "aj4"})


class Posture(Enum):
    UPRIGHT = "upright"
    FACE_DOWN = "face down"
    FACE_UP = "face up"
    RIGHT_SIDE = "right side"
    LEFT_SIDE = "left side"


def posture_from_gravity(acc_mps2: np.ndarray | tuple[float, float, float],
                         fall_tilt_deg: float = FALL_TILT_DEG) -> Posture:
    """The posture that a (filtered) ACC vector (3,), torso frame, m/s^2, says the robot is in.

    Upright while the tilt (angle of ACC from torso +z) is under ``fall_tilt_deg``; otherwise the
    torso axis nearest to "up" names the side it lies on. A zero or non-finite vector -> ValueError.
    """
    a = np.asarray(acc_mps2, dtype=float)
    norm = float(np.linalg.norm(a))
    if not (norm > 0.0 and math.isfinite(norm)):
        raise ValueError(f"no gravity direction in ACC {a.tolist()!r}")
    up = a / norm
    if up[2] > math.cos(math.radians(fall_tilt_deg)):
        return Posture.UPRIGHT
    if abs(up[1]) >= abs(up[0]):
        return Posture.FACE_DOWN if up[1] < 0 else Posture.FACE_UP
    return Posture.RIGHT_SIDE if up[0] < 0 else Posture.LEFT_SIDE


def tilt_from_gravity_deg(acc_mps2: np.ndarray) -> float:
    """Angle between the ACC vector (3,) and torso +z, deg, [0, 180]."""
    a = np.asarray(acc_mps2, dtype=float)
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a[2] / np.linalg.norm(a))))))


# --- keyframe motions -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Keyframe:
    """Reach ``targets_deg`` (perceptor name -> deg) ``duration_s`` after the previous keyframe."""

    duration_s: float
    targets_deg: Mapping[str, float]


@dataclass(frozen=True)
class Motion:
    name: str
    keyframes: tuple[Keyframe, ...]

    @property
    def duration_s(self) -> float:
        return sum(k.duration_s for k in self.keyframes)


def parse_motion(name: str, table: str, robot_type: int = 0) -> Motion:
    """A :class:`Motion` from a text table.

    First non-comment line: the header ``t_s`` then joint names: without side (``lj3``, ``aj1``)
    for both sides, or a full perceptor name (``hj1``, ``laj1``) for one joint. Every further
    line: the time to reach the keyframe (s, > 0) and each column's angle (deg); a side-less
    column gives the right side's angle and the left side gets the mirror (:data:`MIRRORED`). ``#`` starts a
    comment. Angles are clipped to the joint ranges of ``robot_type`` (a keyframe may push a
    joint against its stop on purpose). Bad tables -> ValueError with the line.
    """
    model = nao_model(robot_type)
    header: list[str] | None = None
    frames: list[Keyframe] = []
    for line_no, raw in enumerate(table.splitlines(), 1):
        line = raw.split("#", 1)[0].split()
        if not line:
            continue
        if header is None:
            if line[0] != "t_s":
                raise ValueError(f"{name} line {line_no}: the header starts with t_s, got {line[0]!r}")
            header = line[1:]
            for j in header:
                for n in _sides(j, 0.0, model.joint_names):
                    model.joint(n[0])  # KeyError for a joint this type lacks
            continue
        if len(line) != len(header) + 1:
            raise ValueError(f"{name} line {line_no}: {len(header) + 1} numbers expected, got {len(line)}")
        try:
            values = [float(v) for v in line]
        except ValueError:
            raise ValueError(f"{name} line {line_no}: not a number in {raw.strip()!r}") from None
        if not all(math.isfinite(v) for v in values) or values[0] <= 0.0:
            raise ValueError(f"{name} line {line_no}: times > 0 and finite angles expected")
        targets: dict[str, float] = {}
        for j, deg in zip(header, values[1:]):
            for perceptor, d in _sides(j, deg, model.joint_names):
                joint = model.joint(perceptor)
                targets[perceptor] = min(joint.max_deg, max(joint.min_deg, d))
        frames.append(Keyframe(values[0], targets))
    if header is None or not frames:
        raise ValueError(f"{name}: a header and at least one keyframe are needed")
    return Motion(name, tuple(frames))


def _sides(column: str, deg: float, perceptors: tuple[str, ...]) -> list[tuple[str, float]]:
    """A table column -> (perceptor, deg) pairs: a full name (``hj1``, ``laj1``) is one joint, a
    side-less one (``lj3``) is both sides, the left mirrored for :data:`MIRRORED` joints."""
    if column in perceptors:
        return [(column, deg)]
    return [(f"r{column}", deg), (f"l{column}", -deg if column in MIRRORED else deg)]


class KeyframePlayer:
    """Targets of one :class:`Motion` over time, linearly from where each keyframe started.

    Call :meth:`start` with the measured angles, then :meth:`targets` once per cycle; a joint a
    keyframe does not name holds its last target.
    """

    def __init__(self, motion: Motion, start_deg: Mapping[str, float], dt_s: float = CYCLE_S) -> None:
        self.motion = motion
        self.dt_s = dt_s
        self._index = 0
        self._elapsed_s = 0.0
        self._from_deg = dict(start_deg)
        self._last_deg = dict(start_deg)

    @property
    def done(self) -> bool:
        return self._index >= len(self.motion.keyframes)

    def targets(self) -> dict[str, float]:
        """Joint targets (perceptor -> deg) for the coming cycle; advances time by ``dt_s``."""
        self._elapsed_s += self.dt_s
        while not self.done and self._elapsed_s >= self.motion.keyframes[self._index].duration_s - 1e-9:
            frame = self.motion.keyframes[self._index]
            self._elapsed_s -= frame.duration_s
            self._from_deg.update(frame.targets_deg)
            self._index += 1
        if self.done:
            self._last_deg = dict(self._from_deg)
            return dict(self._last_deg)
        frame = self.motion.keyframes[self._index]
        a = self._elapsed_s / frame.duration_s
        out = dict(self._from_deg)
        for name, goal in frame.targets_deg.items():
            start = self._from_deg.get(name, goal)
            out[name] = start + a * (goal - start)
        self._last_deg = out
        return dict(out)


# --- the motions ----------------------------------------------------------------------------------

#: Relax into a flat lying pose (arms along the body) before any motion: every get-up then starts
#: from the same joint angles, whatever the fall left them at.
LIE_FLAT = """
t_s   lj1  lj2  lj3  lj4  lj5  lj6  aj1  aj2  aj3  aj4  hj1  hj2
0.40   0    0    0    0    0    0  -90    0    0    0    0    0
"""

#: Lying on the right side: swing the upper (left) arm and leg forward, and the torso tips onto
#: its front. Lying on the left side: the mirror image.
ROLL_FROM_RIGHT_SIDE = """
t_s   laj1  laj2  llj3  llj2  raj1
0.30   90    60    60    20   -90
0.40   90    60    60    20   -90
"""
ROLL_FROM_LEFT_SIDE = """
t_s   raj1  raj2  rlj3  rlj2  laj1
0.30   90   -60    60   -20   -90
0.40   90   -60    60   -20   -90
"""


class GetUpState(Enum):
    WATCHING = "watching"  # upright, the walk engine has control
    SETTLING = "settling"  # fallen: relaxing into the lying pose until still
    MOVING = "moving"  # playing a get-up (or side roll) motion
    VERIFYING = "verifying"  # motion done: waiting to be upright and still


class GetUp:
    """The whole get-up behaviour; call :meth:`update` every cycle with the robot's own senses.

    ``update`` returns joint targets (perceptor -> deg) while it has control, ``None`` while the
    walk has it; :attr:`stood_up` turns True for the one update in which control goes back,
    upright and still (the caller then restarts its walk). ``motions`` maps the two lying postures to their motions
    (default: :data:`GET_UP_TABLES` of the robot type).
    """

    def __init__(self, robot_type: int = 0, motions: Mapping[Posture, Motion] | None = None,
                 gain: float = GETUP_GAIN, dt_s: float = CYCLE_S) -> None:
        self.robot_type = robot_type
        self.gain = gain
        self.dt_s = dt_s
        self.motions = dict(motions) if motions is not None else default_motions(robot_type)
        self._lie_flat = parse_motion("lie flat", LIE_FLAT, robot_type)
        self._rolls = {Posture.RIGHT_SIDE: parse_motion("roll from the right side", ROLL_FROM_RIGHT_SIDE, robot_type),
                       Posture.LEFT_SIDE: parse_motion("roll from the left side", ROLL_FROM_LEFT_SIDE, robot_type)}
        #: Motions started since the last success (1 = first try; more = retries).
        self.attempts = 0
        #: Successful get-ups so far.
        self.successes = 0
        #: True for the one update in which control goes back to the walk, upright and still.
        self.stood_up = False
        #: The posture the current motion started from (None while watching).
        self.posture: Posture | None = None
        self.reset()

    def reset(self) -> None:
        """Back to watching, the torso upright (after a beam or a trainer reset, which leave it so).

        The gravity estimate starts at level, as the walk's tilt filter does after a beam: started
        from the first ACC reading (over TCP a landing shock, 55-65 deg off), the slow filter kept it
        tilted for more than 5 cycles, a fall right after the beam.
        """
        self.state = GetUpState.WATCHING
        self._gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
        self._fallen_cycles = 0
        self._still_cycles = 0
        self._state_s = 0.0
        self._player: KeyframePlayer | None = None
        self._hold_deg: dict[str, float] = {}
        self.posture = None
        self.attempts = 0
        self.stood_up = False

    @property
    def active(self) -> bool:
        """True while the get-up, not the walk, drives the joints."""
        return self.state is not GetUpState.WATCHING

    def velocities(self, targets_deg: Mapping[str, float], joint_deg: Mapping[str, float]) -> dict[str, float]:
        """Joint velocity commands (effector -> rad/s) toward ``targets_deg``: the walk engine's servo, stiffer."""
        return servo_velocities(targets_deg, joint_deg, self.robot_type, gain=self.gain)

    def update(self, acc_mps2: np.ndarray, gyro_dps: np.ndarray,
               joint_deg: Mapping[str, float]) -> dict[str, float] | None:
        """One cycle: ACC (3,) m/s^2 and GYR (3,) deg/s in the torso frame, joint angles (perceptor -> deg)."""
        self.stood_up = False
        self._observe(acc_mps2, gyro_dps)
        self._state_s += self.dt_s
        tilt = tilt_from_gravity_deg(self._gravity)
        if self.state is GetUpState.WATCHING:
            self._fallen_cycles = self._fallen_cycles + 1 if tilt > FALL_TILT_DEG else 0
            if self._fallen_cycles < FALL_CONFIRM_CYCLES:
                return None
            self.attempts = 0
            self._start(GetUpState.SETTLING, self._lie_flat, joint_deg)
        if self.state is GetUpState.SETTLING:
            targets = self._next_targets()
            assert self._player is not None
            settled = self._player.done and self._still_cycles >= STILL_CYCLES
            if not (settled or self._state_s >= SETTLE_MAX_S):
                return targets
            posture = posture_from_gravity(self._gravity)
            if posture is Posture.UPRIGHT:  # it never really fell, or a roll left it sitting up
                self._finish()
                return None
            self.posture = posture
            self.attempts += 1
            if posture in self._rolls:
                self._start(GetUpState.MOVING, self._rolls[posture], joint_deg)
            else:
                self._start(GetUpState.MOVING, self.motions[posture], joint_deg)
        if self.state is GetUpState.MOVING:
            targets = self._next_targets()
            assert self._player is not None
            if not self._player.done:
                return targets
            if self.posture in self._rolls:  # a side roll: lie flat again and look where it went
                self._start(GetUpState.SETTLING, self._lie_flat, joint_deg)
                return self._next_targets()
            self.state, self._state_s, self._fallen_cycles = GetUpState.VERIFYING, 0.0, 0
            return targets
        # VERIFYING: hold the last pose until upright and still, or retry after a confirmed fall.
        # One tilted reading is no fall: the gravity estimate can lag a few cycles behind a robot that
        # just came up (the gyro carries it, but the ACC readings that pass the gate are few).
        self._fallen_cycles = self._fallen_cycles + 1 if tilt > FALL_TILT_DEG else 0
        if tilt < UPRIGHT_TILT_DEG and self._still_cycles >= STILL_CYCLES:
            self._finish()
            return None
        if self._fallen_cycles >= FALL_CONFIRM_CYCLES:
            self._start(GetUpState.SETTLING, self._lie_flat, joint_deg)
            return self._next_targets()
        if self._state_s >= VERIFY_MAX_S:
            # Up but still swaying: the walk, which balances, does better than a rigid hold, and far
            # better than relaxing a standing robot into the lying pose.
            if tilt < FALL_TILT_DEG:
                self._finish()
                return None
            self._start(GetUpState.SETTLING, self._lie_flat, joint_deg)
            return self._next_targets()
        return dict(self._hold_deg)

    # --- internals ---------------------------------------------------------------------------------

    def _observe(self, acc_mps2: np.ndarray, gyro_dps: np.ndarray) -> None:
        acc = np.asarray(acc_mps2, dtype=float)
        gyro = np.asarray(gyro_dps, dtype=float)
        still = bool(np.isfinite(gyro).all() and float(np.abs(gyro).max()) < STILL_GYRO_DPS)
        self._still_cycles = self._still_cycles + 1 if still else 0
        if np.isfinite(gyro).all():
            # Carry the gravity direction through this cycle's rotation (a vector fixed in the world
            # turns by -omega dt in the torso frame): while limbs hit the ground most ACC readings
            # fail the gate, and without this the estimate would lag the torso by a whole motion.
            # (dg/dt = -omega x g, one Euler step, length kept: at 400 deg/s a cycle turns 8 deg).
            turned = self._gravity - np.cross(np.radians(gyro), self._gravity) * self.dt_s
            self._gravity = turned * (np.linalg.norm(self._gravity) / np.linalg.norm(turned))
        norm = float(np.linalg.norm(acc))
        if not (math.isfinite(norm) and abs(norm - GRAVITY_MPS2) < ACC_GATE_MPS2):
            return
        tau_s = GRAVITY_FILTER_STILL_S if still else GRAVITY_FILTER_MOVING_S
        a = self.dt_s / (tau_s + self.dt_s)
        self._gravity = (1.0 - a) * self._gravity + a * acc

    def _start(self, state: GetUpState, motion: Motion, joint_deg: Mapping[str, float]) -> None:
        self.state, self._state_s = state, 0.0
        self._player = KeyframePlayer(motion, joint_deg, self.dt_s)

    def _next_targets(self) -> dict[str, float]:
        assert self._player is not None
        self._hold_deg = self._player.targets()
        return dict(self._hold_deg)

    def _finish(self) -> None:
        if self.posture is not None:
            self.successes += 1
        self.stood_up = True
        self.state, self._state_s = GetUpState.WATCHING, 0.0
        self._fallen_cycles = 0
        self._player = None
        self.posture = None


#: The get-ups, one table per lying posture, starting from :data:`LIE_FLAT`. Columns: the time to
#: reach the row (s), then the right side's angles (deg; the left mirrored); the last row goes into
#: the walk's stand pose. Face down: the classic Nao front get-up (arms push the chest up, knees
#: come under the hips with the legs splayed, back onto the feet, crouch), its five phases tuned by
#: CMA-ES on gaitforge's physics with six fresh randomised starts per candidate
#: (bench/tune_getup.py; FC Portugal's front get-up never stands here). Face up: FC Portugal's
#: type-0 Get_Up_Back keyframes (FCPCodebase behaviors/slot/r0, sign flips undone), tuned by a
#: (1+1)-ES over every number, then by CMA-ES with 24 fresh randomised starts per candidate
#: (bench/tune_getup.py --face up --base-table --starts 24 --sigma 0.25; the mean after 8 generations).
#: bench/getup.py measures both. Values past a joint's range push it against its stop on purpose.
GET_UP_TABLES: dict[Posture, str] = {
    Posture.FACE_DOWN: """
t_s     lj1    lj2    lj3    lj4    lj5    lj6    aj1    aj2    aj3    aj4
0.39  -40.1    9.8  -38.1  -38.8  -89.9   31.5  -26.5  -64.6    3.4  -48.3   # arms out and forward, legs back
0.10   14.6   37.1   21.7   -7.1   17.2  -12.3   47.4    3.3  -94.6  -43.1   # push up on the arms
0.77 -112.5  -36.0  116.2 -108.9   38.1   76.7   47.4  -66.2   26.6   34.8   # knees under the hips, legs splayed
0.10  -65.5   -9.2  112.8 -139.6   52.1   60.0   28.3  -12.6   -2.1   -5.0   # back onto the feet
0.02   48.5   -7.4   35.4  -80.4   19.3  -33.6 -131.1  -89.5    1.5   -0.7   # crouch, arms back
0.50    0.0    0.0   23.2  -61.8   38.5    0.0  -80.0  -15.0    0.0   15.0   # the walk's stand pose
""",
    Posture.FACE_UP: """
t_s     lj1    lj2    lj3    lj4    lj5    lj6    aj1    aj2    aj3    aj4
0.02  -49.4    2.9  108.3   28.9   15.0   -7.9   60.3   57.7 -119.7   91.8   # legs up, arms back
0.24  -63.0   17.6   35.6   19.1   51.9  -15.0  -11.2  -57.8  103.4   49.7   # swing forward: sit up
0.34  -45.4  -36.9  144.6  -47.1  -56.5   25.1   75.9   50.9  -94.2  -21.2
0.07  -75.1  -60.6   24.3  -66.5  -61.3   17.8   46.5 -121.2  122.6   22.9
0.09  -39.1  -59.7  129.5 -182.5   24.5   69.4  -36.5   -3.1 -114.2   85.3   # feet under the hips
0.20   -6.8  -47.9  142.6 -123.2   39.3   17.5   47.4    8.8   26.7  -21.2   # squat
0.50    0.0    0.0   23.2  -61.8   38.5    0.0  -80.0  -15.0    0.0   15.0   # the walk's stand pose
""",
}


#: Per-type replacements of :data:`GET_UP_TABLES`, each tuned on its own type: the type-0 tables, tuned on
#: type 0, stood types 1-3 up far less often (bench/getup.py seeds 0-9, walked on of 100: face down 73 / 63 /
#: 70, face up 76 / 86 / 88 for types 1 / 2 / 3). The face-up searches started from type 0's face-up table as
#: it was before its own CMA re-tune, which had served types 1-3 better. Type 4 (type 0's legs) keeps type
#: 0's face-up table.
#: Type 1, face up: bench/tune_getup.py --type 1 --face up --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, CMA's mean after 20 generations (docs/walk_engine.md, "Get-up").
TYPE1_FACE_UP = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.05 -36.5 -27.1 108.6 32.7 16.5 -27.8 72.4 38.5 -117.9 81.9
0.20 -79.4 16.1 28.1 9.2 57.9 -9.4 -15.9 -66.6 91.2 66.7
0.40 -45.7 -49.4 123.7 -46.9 -61.4 32.8 71.5 67.7 -106.4 -18.8
0.06 -90.9 -68.0 15.1 -66.1 -70.2 24.7 60.7 -122.0 109.6 28.8
0.10 -22.0 -49.1 121.6 -179.4 34.1 74.9 -32.1 -3.2 -95.3 93.4
0.09 11.4 -37.1 133.4 -137.0 45.0 -0.2 35.9 24.0 8.1 -6.6
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 1, face down: bench/tune_getup.py --type 1 --face down --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, the best candidate after 10 generations (docs/walk_engine.md, "Get-up").
TYPE1_FACE_DOWN = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.38 -38.9 6.4 -44.8 -37.2 -97.1 33.5 -33.7 -65.1 2.7 -39.4
0.07 7.5 33.9 16.1 -10.0 19.3 -8.4 55.7 -0.4 -81.4 -33.2
0.76 -124.0 -36.4 116.6 -120.4 38.5 75.7 43.5 -63.1 31.6 32.4
0.11 -68.8 -13.1 113.2 -137.0 49.3 48.9 31.2 -20.6 -1.5 3.9
0.02 42.6 -14.7 41.3 -80.5 22.0 -29.0 -131.3 -91.0 -3.2 -16.1
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 2, face down: bench/tune_getup.py --type 2 --face down --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, the best candidate after 18 generations (docs/walk_engine.md, "Get-up").
TYPE2_FACE_DOWN = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.42 -42.5 2.3 -44.8 -29.1 -89.5 18.0 -22.9 -60.5 4.4 -46.4
0.09 12.7 41.8 33.2 3.9 19.6 -24.7 46.5 9.3 -99.1 -62.8
0.80 -117.4 -30.0 114.1 -116.6 40.5 71.0 45.6 -54.6 18.0 48.4
0.02 -57.4 -16.3 115.0 -144.5 61.4 56.4 20.8 -8.3 -11.3 -10.4
0.05 37.9 -16.0 32.9 -87.6 14.7 -25.9 -140.6 -82.6 12.6 -9.6
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 2, face up: bench/tune_getup.py --type 2 --face up --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, CMA's mean after 16 generations (docs/walk_engine.md, "Get-up").
TYPE2_FACE_UP = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.02 -44.9 -8.7 99.0 23.9 4.6 -3.0 51.7 44.2 -120.3 75.5
0.24 -69.5 18.4 36.5 7.7 49.5 -0.6 -17.1 -66.0 104.7 57.0
0.33 -42.6 -42.0 148.6 -42.0 -70.8 40.4 68.8 46.1 -104.1 -23.0
0.08 -79.0 -68.8 28.7 -75.1 -54.8 21.5 60.6 -125.8 125.4 20.8
0.07 -17.9 -63.0 132.8 -177.4 38.7 77.4 -45.2 -25.1 -100.6 91.8
0.06 13.0 -47.9 146.6 -130.5 41.5 3.5 38.4 24.6 7.9 -21.8
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 3, face down: bench/tune_getup.py --type 3 --face down --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, the best candidate after 14 generations (docs/walk_engine.md, "Get-up").
TYPE3_FACE_DOWN = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.38 -47.5 7.1 -45.2 -40.9 -87.8 23.5 -33.8 -69.8 10.5 -31.1
0.08 -3.9 41.0 5.9 -7.3 10.5 -2.9 45.2 4.8 -92.5 -34.3
0.74 -106.7 -31.7 105.2 -115.2 37.0 74.1 53.0 -69.4 33.1 49.3
0.10 -67.4 1.9 104.8 -146.3 47.0 52.7 31.2 6.4 3.7 -4.7
0.02 31.6 -19.8 36.0 -81.1 21.2 -29.3 -129.9 -98.5 -4.6 2.2
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 3, face up: bench/tune_getup.py --type 3 --face up --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, the best candidate after 10 generations (docs/walk_engine.md, "Get-up").
TYPE3_FACE_UP = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.02 -33.8 1.4 98.8 13.8 -6.1 -15.8 48.6 58.2 -111.9 92.8
0.26 -57.1 16.8 24.4 12.9 38.1 -15.5 -10.4 -66.3 106.1 45.4
0.30 -48.9 -35.0 152.1 -46.3 -47.5 37.1 62.8 49.1 -106.9 -26.1
0.04 -78.6 -82.4 31.0 -64.6 -64.7 31.2 48.4 -131.1 116.9 12.9
0.12 4.5 -59.9 139.7 -180.1 38.5 82.1 -21.6 -21.3 -113.9 85.1
0.05 7.3 -38.4 125.4 -123.6 37.4 7.6 35.3 29.8 18.4 -27.5
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

#: Type 4, face down: bench/tune_getup.py --type 4 --face down --base-table --popsize 12 --starts 24
#: --sigma 0.25 --seed 7, the best candidate after 10 generations (docs/walk_engine.md, "Get-up").
TYPE4_FACE_DOWN = """
t_s lj1 lj2 lj3 lj4 lj5 lj6 aj1 aj2 aj3 aj4
0.37 -44.7 24.2 -40.7 -41.9 -96.1 27.6 -34.7 -54.7 7.4 -43.9
0.05 9.9 52.9 16.4 6.3 26.3 -21.0 52.5 17.4 -84.4 -34.8
0.69 -119.5 -47.7 114.3 -111.3 26.2 78.0 53.7 -77.8 31.6 30.8
0.08 -65.8 4.8 106.4 -137.5 51.0 57.0 34.2 -2.9 -4.5 -3.0
0.02 37.8 -14.3 39.0 -86.5 12.3 -45.0 -120.5 -72.4 9.0 -1.8
0.50 0.0 0.0 23.2 -61.8 38.5 0.0 -80.0 -15.0 0.0 15.0
"""

GET_UP_TABLES_BY_TYPE: dict[int, dict[Posture, str]] = {
    1: {Posture.FACE_DOWN: TYPE1_FACE_DOWN, Posture.FACE_UP: TYPE1_FACE_UP},
    2: {Posture.FACE_DOWN: TYPE2_FACE_DOWN, Posture.FACE_UP: TYPE2_FACE_UP},
    3: {Posture.FACE_DOWN: TYPE3_FACE_DOWN, Posture.FACE_UP: TYPE3_FACE_UP},
    4: {Posture.FACE_DOWN: TYPE4_FACE_DOWN},
}


def default_motions(robot_type: int = 0) -> dict[Posture, Motion]:
    """:data:`GET_UP_TABLES`, with :data:`GET_UP_TABLES_BY_TYPE`'s replacements, parsed for ``robot_type``."""
    tables = {**GET_UP_TABLES, **GET_UP_TABLES_BY_TYPE.get(robot_type, {})}
    return {posture: parse_motion(f"get up from {posture.value}", table, robot_type)
            for posture, table in tables.items()}
