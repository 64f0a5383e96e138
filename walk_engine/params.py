"""Walk parameter sets: the documented format, TOML files and UT's key/value files.

Every parameter is listed once in :data:`PARAM_SPECS` with its unit, its
optimisation bounds (ut-walk.md section 2.3, "SimSpark-like dynamics") and its
meaning. Units follow UT's files (mm, rad, s) so that UT's released sets load
unchanged; gaitforge's additions use the unit in their name.

File formats:

* TOML (gaitforge): a ``[walk]`` table with one key per parameter, written by
  :func:`save_params` with the unit, bounds and meaning as comments, plus the
  optional top-level keys ``name`` and ``description``. Keys left out keep
  their defaults; unknown keys are an error. ``[walk.typeN]`` tables replace
  values for robot type N; ``[walk.<mode>.typeN]`` tables (a mode of
  :data:`WALK_MODES`) replace them again while the walk runs in that mode, the
  way UT Austin Villa keeps a separate set for going to a position.
* UT's ``key<TAB>value`` files (``defaultParams_t0.txt``): ``//``, ``#`` and
  ``/* */`` comments, later files override earlier ones; ``utwalk_X``,
  ``pos_utwalk_X`` or ``app_utwalk_X`` keys fill parameter ``X`` depending on
  the chosen set. Non-walk keys (getup, kick) are ignored.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

SWING_PROFILES = ("ut", "sine")


@dataclass(frozen=True)
class ParamSpec:
    """Unit, optimisation bounds and meaning of one numeric walk parameter."""

    name: str
    unit: str
    lo: float
    hi: float
    doc: str


_S = ParamSpec
#: Every numeric parameter, in file order. Bounds are for optimisers (CMA-ES etc.);
#: files may hold values outside them (UT's own sets do), they are not clipped on load.
PARAM_SPECS: tuple[ParamSpec, ...] = (
    _S("max_step_size_angle", "rad/step", 0.3, 2.5, "rotation per step at turn = 1 (hip yaw-pitch amplitude)"),
    _S("max_step_size_x", "mm/step", 20, 200, "forward step at vx = 1"),
    _S("max_step_size_y", "mm/step", 20, 160, "side step at vy = 1"),
    _S("shift_amount", "mm", -50, 40, "amplitude of the LIPM lateral sway; > 0 shifts the torso over the stance foot"),
    _S("walk_height", "mm", 120, 272, "hip-joint to ankle-pitch-joint height; also sets k = sqrt(g/h); "
       "clipped by the IK to the leg length of the type"),
    _S("step_height", "mm", 10, 110, "peak swing-foot lift of the raised-cosine profile"),
    _S("fraction_still", "phase", 0, 0.75, "part of the phase before the swing foot moves in x/y/yaw"),
    _S("fraction_on_ground", "phase", -0.8, 0.4, "delay before lift-off (z); < 0 lifts before the phase starts"),
    _S("fraction_moving", "phase", 0.4, 1.0, "length of the x/y/yaw swing window"),
    _S("fraction_in_air", "phase", 0.4, 1.9, "duration of the z lift; fg + fa > 1 keeps the foot up across the switch"),
    _S("phase_length", "s", 0.03, 0.45, "duration of one step (one phase unit)"),
    _S("default_com_pos_x", "mm", -80, 20, "x added to the desired CoM (expected sensed - commanded bias)"),
    _S("pid_step_size_x", "1/frame", 0.005, 0.2, "per-frame P factor of forward step-size changes"),
    _S("pid_step_size_y", "1/frame", 0.005, 0.2, "per-frame P factor of side step-size changes"),
    _S("pid_step_size_rot", "1/frame", 0.005, 0.2, "per-frame P factor of turn step-size changes"),
    _S("max_normal_com_error", "mm", -40, 80, "mean CoM error below which steps are not slowed"),
    _S("max_acceptable_com_error", "mm", 5, 220, "mean CoM error at which steps reach 0 (must exceed normal)"),
    _S("fwd_offset", "mm", -10, 10, "constant forward offset of both feet relative to the hip centre"),
    _S("fwd_offset_factor", "1", 0, 1.6, "feet shifted by -factor x step_x (torso leans into the step)"),
    _S("swing_ankle_offset", "rad", -0.35, 0.15, "swing-foot pitch at landing, < 0 = toe up; active when fg + fa < 1"),
    _S("pid_tilt", "rad/rad", -0.4, 0.4, "foot targets rotated by -k x torso pitch"),
    _S("pid_roll", "rad/rad", -0.4, 0.4, "foot targets rotated by -k x torso roll"),
    _S("pid_com_x", "mm/mm", 0.4, 1.7, "feet shifted by -k x sensed CoM x (forward)"),
    _S("pid_com_y", "mm/mm", 0.4, 1.7, "feet shifted by -k x sensed CoM y (left)"),
    _S("pid_com_z", "mm/mm", -0.25, 0.25, "feet shifted by -k x sensed CoM height"),
    _S("pid_arm_x", "deg/mm", -0.6, 0.3, "shoulder pitch offset per mm of CoM error (desired - sensed), forward"),
    _S("pid_arm_y", "deg/mm", -0.6, 0.3, "shoulder roll offset per mm of CoM error, lateral"),
    _S("balance_hip_pitch", "rad/rad", -1, 1, "hip pitch += k x torso pitch (HTWK-style)"),
    _S("balance_knee_pitch", "rad/rad", -1, 1, "knee pitch += k x torso pitch"),
    _S("balance_hip_roll", "rad/rad", -1, 1, "hip roll += k x torso roll"),
    _S("balance_ankle_roll", "rad/rad", -1, 1, "ankle roll += k x torso roll"),
    _S("balance_hip_roll_rate", "s", -0.2, 0.2, "hip roll += k x torso roll rate (gyro, rad/s): damping"),
    _S("balance_ankle_roll_rate", "s", -0.2, 0.2, "ankle roll += k x torso roll rate (gyro, rad/s): damping"),
    _S("balance_ankle_pitch_rate", "s", -0.2, 0.2, "ankle pitch += k x torso pitch rate (gyro, rad/s): damping"),
    _S("toe_const_offset", "rad", -0.5, 0.5, "type 4: toe pitch = c + a cos(pi (t' + phi))"),
    _S("toe_amplitude", "rad", -0.5, 0.5, "type 4: toe pitch amplitude"),
    _S("toe_phase_offset", "phase", -0.3, 0.3, "type 4: toe phase offset (1 = one step)"),
    _S("ankle_const_offset", "rad", -0.2, 0.2, "type 4: ankle pitch counter-term constant"),
    _S("ankle_amplitude", "rad", -0.2, 0.2, "type 4: ankle pitch counter-term amplitude"),
    _S("ankle_phase_offset", "phase", -0.3, 0.3, "type 4: ankle counter-term phase offset"),
    # gaitforge additions (not in UT's files)
    _S("foot_spread_mm", "mm", -20, 40, "extra lateral distance between the feet beyond the hip spacing"),
    _S("sine_h_mm", "mm", 0, 150, "paper eq. 11: amplitude h of the sinusoidal swing-height reference"),
    _S("sine_dh_mm", "mm", -50, 100, "paper eq. 11: offset delta-h (h - dh = peak lift)"),
    _S("sine_delta_rad", "rad", -math.pi, math.pi, "paper eq. 11: phase offset delta of the sinusoid"),
    _S("target_lead_s", "s", 0, 0.1, "trajectories are evaluated this far ahead of the clock "
       "(compensates the servo lag and the 2-cycle action delay)"),
    _S("servo_gain", "(rad/s)/deg", 0.05, 0.6, "joint servo P gain for WalkEngine.servo (UT: 0.15)"),
    _S("servo_late_catchup", "1", 0, 1.5, "share of a detected late step's lost joint motion added to the next "
       "command (walk_engine.servo.late_step_catchup; 0 = off)"),
    _S("servo_prediction", "1", 0, 1, "share of the still-pending previous command assumed done before "
       "the new one acts (0 = UT, 1 = full 2-cycle delay compensation)"),
    _S("arm_shoulder_pitch_deg", "deg", -120, 0, "arm pose: shoulder pitch (aj1; -90 = arms down)"),
    _S("arm_shoulder_roll_deg", "deg", 0, 45, "arm pose: shoulder roll away from the body (aj2)"),
    _S("arm_elbow_yaw_deg", "deg", -90, 90, "arm pose: elbow yaw (aj3), mirrored for the left arm"),
    _S("arm_elbow_roll_deg", "deg", 0, 90, "arm pose: elbow bend (aj4)"),
)
del _S

_SPEC_BY_NAME = {s.name: s for s in PARAM_SPECS}

#: Walk modes that may carry their own per-type values (``WalkParams.mode_overrides``):
#: "target" is walking to a field pose (agent_client.target_walk: sideways, backwards, turning
#: and their mixes, where a set tuned for straight ahead may fall). No mode: the plain set.
WALK_MODES: tuple[str, ...] = ("target",)


def _is_finite_number(v: Any) -> bool:
    """A real int or float (not a bool) that is finite: what a walk parameter may hold."""
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _clean_changes(changes: Mapping[str, Any], where: str) -> dict[str, float]:
    """``changes`` checked (known names, finite numbers) as a {name: float} dict."""
    if not isinstance(changes, Mapping):
        raise ValueError(f"{where} must be a table of walk parameters, got {changes!r}")
    bad = sorted(set(changes) - set(_SPEC_BY_NAME))
    if bad:
        raise ValueError(f"{where}: unknown walk parameters {bad}")
    for k, v in changes.items():
        if not _is_finite_number(v):
            raise ValueError(f"{where}[{k!r}] must be a finite number, got {v!r}")
    return {k: float(v) for k, v in changes.items()}


@dataclass(frozen=True)
class WalkParams:
    """One walk parameter set (see :data:`PARAM_SPECS` for units and bounds).

    Defaults are UT's hand-tuned "slow and stable" engine defaults
    (``defaultParams.txt``) plus neutral gaitforge additions.
    """

    max_step_size_angle: float = 1.22
    max_step_size_x: float = 50.0
    max_step_size_y: float = 40.0
    shift_amount: float = 20.0
    walk_height: float = 175.0
    step_height: float = 20.0
    fraction_still: float = 0.2
    fraction_on_ground: float = 0.2
    fraction_moving: float = 0.6
    fraction_in_air: float = 0.6
    phase_length: float = 0.38
    default_com_pos_x: float = 0.0
    pid_step_size_x: float = 0.03
    pid_step_size_y: float = 0.03
    pid_step_size_rot: float = 0.03
    max_normal_com_error: float = 7.5
    max_acceptable_com_error: float = 12.5
    fwd_offset: float = 2.5
    fwd_offset_factor: float = 0.5
    swing_ankle_offset: float = -0.087266463
    pid_tilt: float = 0.15
    pid_roll: float = 0.2
    pid_com_x: float = 1.0
    pid_com_y: float = 1.0
    pid_com_z: float = 0.0
    pid_arm_x: float = 0.0
    pid_arm_y: float = 0.0
    balance_hip_pitch: float = 0.0
    balance_knee_pitch: float = 0.0
    balance_hip_roll: float = 0.0
    balance_ankle_roll: float = 0.0
    balance_hip_roll_rate: float = 0.0
    balance_ankle_roll_rate: float = 0.0
    balance_ankle_pitch_rate: float = 0.0
    toe_const_offset: float = 0.0
    toe_amplitude: float = 0.0
    toe_phase_offset: float = 0.0
    ankle_const_offset: float = 0.0
    ankle_amplitude: float = 0.0
    ankle_phase_offset: float = 0.0
    foot_spread_mm: float = 0.0
    sine_h_mm: float = 40.0
    sine_dh_mm: float = 20.0
    sine_delta_rad: float = 0.0
    target_lead_s: float = 0.0
    servo_gain: float = 0.15
    servo_prediction: float = 0.0
    servo_late_catchup: float = 0.0
    arm_shoulder_pitch_deg: float = -80.0
    arm_shoulder_roll_deg: float = 15.0
    arm_elbow_yaw_deg: float = 0.0
    arm_elbow_roll_deg: float = 15.0
    #: Swing-height profile: "ut" (raised cosine, step_height/fraction_on_ground/fraction_in_air)
    #: or "sine" (paper eq. 11-12, sine_h_mm/sine_dh_mm/sine_delta_rad, period 2 x phase_length).
    swing_profile: str = "ut"
    #: Free-text name of the set (kept through save/load).
    name: str = field(default="", compare=False)
    #: Per-robot-type overrides, robot type -> {parameter: value}; applied by :meth:`for_type`
    #: (WalkEngine does so for its type). TOML: ``[walk.type3]`` tables.
    type_overrides: Mapping[int, Mapping[str, float]] = field(default_factory=dict)
    #: Per-mode, per-type overrides, mode (:data:`WALK_MODES`) -> robot type -> {parameter: value},
    #: applied over ``type_overrides`` by ``for_type(t, mode)``. TOML: ``[walk.target.type1]`` tables.
    mode_overrides: Mapping[str, Mapping[int, Mapping[str, float]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for spec in PARAM_SPECS:
            v = getattr(self, spec.name)
            if not _is_finite_number(v):
                raise ValueError(f"walk parameter {spec.name!r} must be a finite number, got {v!r}")
            object.__setattr__(self, spec.name, float(v))
        if self.swing_profile not in SWING_PROFILES:
            raise ValueError(f"swing_profile must be one of {SWING_PROFILES}, got {self.swing_profile!r}")
        if self.phase_length <= 0.0:
            raise ValueError(f"phase_length must be > 0 s, got {self.phase_length}")
        if self.walk_height <= 0.0:
            raise ValueError(f"walk_height must be > 0 mm, got {self.walk_height}")
        object.__setattr__(self, "type_overrides", _clean_per_type(self.type_overrides, "type_overrides"))
        modes: dict[str, dict[int, dict[str, float]]] = {}
        for mode, per_type in dict(self.mode_overrides).items():
            if mode not in WALK_MODES:
                raise ValueError(f"mode_overrides: unknown walk mode {mode!r} (known: {WALK_MODES})")
            modes[mode] = _clean_per_type(per_type, f"mode_overrides[{mode!r}]")
        object.__setattr__(self, "mode_overrides", modes)

    def for_type(self, robot_type: int, mode: str | None = None) -> WalkParams:
        """The set with ``robot_type``'s overrides applied, then ``mode``'s for that type (none left)."""
        if mode is not None and mode not in WALK_MODES:
            raise ValueError(f"unknown walk mode {mode!r} (known: {WALK_MODES})")
        changes = dict(self.type_overrides.get(robot_type, {}))
        name = f"{self.name} [type {robot_type}]" if changes else self.name
        mode_changes = self.mode_overrides.get(mode, {}).get(robot_type, {}) if mode else {}
        if mode_changes:
            changes.update(mode_changes)
            name = f"{self.name} [type {robot_type}, {mode}]"
        return self.replace(name=name, type_overrides={}, mode_overrides={}, **changes)

    def replace(self, **changes: Any) -> WalkParams:
        """A copy with some parameters changed (names checked by ``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    # -- vectors for optimisers -------------------------------------------------
    def to_vector(self, names: Sequence[str]) -> np.ndarray:
        """The values of ``names`` as an array (len(names),)."""
        return np.array([getattr(self, n) for n in names], dtype=float)

    def from_vector(self, names: Sequence[str], values: Iterable[float], clip: bool = True) -> WalkParams:
        """A copy with ``names`` set from ``values``, clipped to the bounds unless ``clip`` is False."""
        changes: dict[str, float] = {}
        for n, v in zip(names, values, strict=True):
            s = _SPEC_BY_NAME[n]
            changes[n] = float(min(s.hi, max(s.lo, v))) if clip else float(v)
        return self.replace(**changes)


def _clean_per_type(per_type: Mapping[int, Mapping[str, Any]], where: str) -> dict[int, dict[str, float]]:
    """A robot type -> changes mapping checked: types 0-4, known names, finite numbers."""
    clean: dict[int, dict[str, float]] = {}
    for t, changes in dict(per_type).items():
        if isinstance(t, bool) or t not in range(5):
            raise ValueError(f"{where}: unknown robot type {t!r}")
        clean[int(t)] = _clean_changes(changes, f"{where}[{t}]")
    return clean


def param_bounds(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper optimisation bounds of ``names``, two arrays (len(names),)."""
    unknown = [n for n in names if n not in _SPEC_BY_NAME]
    if unknown:
        raise KeyError(f"unknown walk parameters: {unknown}")
    return (np.array([_SPEC_BY_NAME[n].lo for n in names]), np.array([_SPEC_BY_NAME[n].hi for n in names]))


# -- TOML ---------------------------------------------------------------------------
_FORMAT_TAG = "gaitforge-walk-params/1"


def params_to_toml(params: WalkParams, description: str = "") -> str:
    """The TOML text of ``params`` with units, bounds and meanings as comments."""
    lines = [
        "# gaitforge walk parameter set (walk_engine.params). Units: mm, rad, s unless the key says otherwise.",
        "# Each key: '# unit, optimisation bounds [lo, hi]: meaning'. Keys left out keep their defaults.",
        f'format = "{_FORMAT_TAG}"',
        f"name = {_toml_str(params.name)}",
    ]
    if description:
        lines.append(f"description = {_toml_str(description)}")
    lines += ["", "[walk]", "# swing-height profile: \"ut\" (raised cosine) or \"sine\" (paper eq. 11-12)",
              f"swing_profile = {_toml_str(params.swing_profile)}"]
    for s in PARAM_SPECS:
        lines.append(f"# {s.unit}, [{s.lo:g}, {s.hi:g}]: {s.doc}")
        lines.append(f"{s.name} = {repr(float(getattr(params, s.name)))}")
    for t, changes in sorted(params.type_overrides.items()):
        lines += ["", f"# robot type {t}: these replace the values above", f"[walk.type{t}]"]
        lines += [f"{k} = {repr(float(v))}" for k, v in changes.items()]
    for mode, per_type in sorted(params.mode_overrides.items()):
        for t, changes in sorted(per_type.items()):
            lines += ["", f"# robot type {t} walking in mode {mode!r}: these replace the values above", f"[walk.{mode}.type{t}]"]
            lines += [f"{k} = {repr(float(v))}" for k, v in changes.items()]
    return "\n".join(lines) + "\n"


def _toml_str(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def params_from_toml(text: str, source: str = "<string>") -> WalkParams:
    """Parse TOML text into a :class:`WalkParams`; raises ValueError with the source on bad input."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {exc}") from exc
    fmt = doc.get("format", _FORMAT_TAG)
    if fmt != _FORMAT_TAG:
        raise ValueError(f"{source}: unsupported format {fmt!r}, expected {_FORMAT_TAG!r}")
    extra_top = set(doc) - {"format", "name", "description", "walk"}
    if extra_top:
        raise ValueError(f"{source}: unknown top-level keys {sorted(extra_top)}")
    walk = doc.get("walk", {})
    if not isinstance(walk, dict):
        raise ValueError(f"{source}: [walk] must be a table")
    walk = dict(walk)
    overrides = _pop_type_tables(walk, "walk", source)
    modes = {}
    for mode in [k for k in walk if k in WALK_MODES]:
        table = walk.pop(mode)
        if not isinstance(table, dict):
            raise ValueError(f"{source}: [walk.{mode}] must be a table")
        table = dict(table)
        modes[mode] = _pop_type_tables(table, f"walk.{mode}", source)
        if table:
            raise ValueError(f"{source}: [walk.{mode}] holds only [walk.{mode}.typeN] tables, got {sorted(table)}")
    allowed = set(_SPEC_BY_NAME) | {"swing_profile"}
    unknown = sorted(set(walk) - allowed)
    if unknown:
        raise ValueError(f"{source}: unknown walk parameters {unknown}")
    try:
        return WalkParams(name=str(doc.get("name", "")), type_overrides=overrides, mode_overrides=modes, **walk)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {exc}") from exc


def _pop_type_tables(table: dict[str, Any], prefix: str, source: str) -> dict[int, Any]:
    """Remove the ``typeN`` sub-tables from ``table``; returns {N: sub-table}."""
    out = {}
    for key in [k for k in table if re.fullmatch(r"type[0-9]+", k)]:
        sub = table.pop(key)
        if not isinstance(sub, dict):
            raise ValueError(f"{source}: [{prefix}.{key}] must be a table")
        out[int(key[4:])] = sub
    return out


def save_params(params: WalkParams, path: str | Path, description: str = "") -> None:
    """Write ``params`` as TOML to ``path`` (written to a temporary file first, then renamed)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(params_to_toml(params, description), encoding="utf-8")
    tmp.replace(path)


# -- UT key/value files -----------------------------------------------------------------
UT_SETS = {"": "utwalk_", "utwalk": "utwalk_", "pos": "pos_utwalk_", "app": "app_utwalk_"}


def parse_ut_text(text: str, source: str = "<string>") -> dict[str, str]:
    """UT ``key<TAB>value`` text -> {key: value string}; comments removed, later keys win."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    if "/*" in text:
        raise ValueError(f"{source}: unterminated /* comment")
    out: dict[str, str] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("//", 1)[0].split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ValueError(f"{source}:{lineno}: expected 'key<TAB>value', got {raw.strip()!r}")
        out[parts[0]] = parts[1]
    return out


def params_from_ut(texts: Sequence[tuple[str, str]], ut_set: str = "", base: WalkParams | None = None) -> WalkParams:
    """Build a set from UT files given as (source name, text) pairs, applied in order.

    ``ut_set`` picks the keys: "" or "utwalk" (``utwalk_*``), "pos" or "app".
    """
    if ut_set not in UT_SETS:
        raise ValueError(f"unknown UT parameter set {ut_set!r}; expected one of {sorted(UT_SETS)}")
    prefix = UT_SETS[ut_set]
    changes: dict[str, float] = {}
    for source, text in texts:
        for key, value in parse_ut_text(text, source).items():
            if not key.startswith(prefix):
                continue
            name = key[len(prefix):]
            if name not in _SPEC_BY_NAME:
                raise ValueError(f"{source}: unknown UT walk parameter {key!r}")
            try:
                changes[name] = float(value)
            except ValueError:
                raise ValueError(f"{source}: {key} has non-numeric value {value!r}") from None
    params = base if base is not None else WalkParams()
    name = "+".join(Path(s).name for s, _ in texts) + (f" [{ut_set}]" if ut_set else "")
    return params.replace(name=name, **changes)


# -- one entry point ----------------------------------------------------------------
def load_params(path: str | Path | None = None, *, ut_set: str = "",
                ut_base: Sequence[str | Path] = ()) -> WalkParams:
    """Load a parameter set; the format follows the suffix.

    * ``None``: the packaged default set (``walk_engine/params/default.toml``);
    * ``*.toml``: a gaitforge TOML set;
    * ``*.txt``: a UT key/value file, applied over the files in ``ut_base``
      (e.g. UT's ``defaultParams.txt``) and over :class:`WalkParams` defaults;
      ``ut_set`` picks ``utwalk_`` (""), ``pos_`` or ``app_`` keys.
    """
    if path is None:
        text = resources.files("walk_engine").joinpath("params/default.toml").read_text(encoding="utf-8")
        return params_from_toml(text, "walk_engine/params/default.toml")
    path = Path(path)
    if path.suffix == ".toml":
        return params_from_toml(_read(path), str(path))
    if path.suffix == ".txt":
        files = [Path(p) for p in ut_base] + [path]
        return params_from_ut([(str(p), _read(p)) for p in files], ut_set)
    raise ValueError(f"{path}: unknown parameter file type (expected .toml or .txt)")


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read walk parameters from {path}: {exc}") from exc
