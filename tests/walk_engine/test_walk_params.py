"""Walk parameter files: TOML round trip, UT key/value loader, errors."""

import math
from pathlib import Path

import pytest

from walk_engine.params import PARAM_SPECS, WalkParams, load_params, param_bounds, params_from_toml, save_params

pytestmark = pytest.mark.fast

# CI checks shared/ out at ../shared relative to the repository root.
REF_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "ut-walk-params"


def test_every_spec_is_a_field_with_sane_bounds():
    fields = set(WalkParams.__dataclass_fields__)
    for s in PARAM_SPECS:
        assert s.name in fields
        assert s.lo < s.hi and s.unit and s.doc


def test_toml_round_trip_is_exact(tmp_path):
    p = WalkParams(name="x").replace(phase_length=0.1234567890123, shift_amount=-7.25, swing_profile="sine")
    path = tmp_path / "p.toml"
    save_params(p, path, description='with "quotes"')
    q = load_params(path)
    assert q == p and q.name == "x"
    text = path.read_text()
    assert "# s, [0.03, 0.45]" in text  # unit and bounds are documented in the file


def test_packaged_default_loads():
    p = load_params()
    assert isinstance(p, WalkParams)
    assert p.phase_length > 0


def test_toml_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="unknown walk parameters"):
        params_from_toml("[walk]\nphase_lenght = 0.2\n")
    with pytest.raises(ValueError, match="finite number"):
        params_from_toml('[walk]\nphase_length = "fast"\n')
    with pytest.raises(ValueError, match="not valid TOML"):
        params_from_toml("[walk\n")
    with pytest.raises(ValueError, match="swing_profile"):
        params_from_toml('[walk]\nswing_profile = "hop"\n')
    with pytest.raises(ValueError, match="cannot read"):
        load_params(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="unknown parameter file type"):
        load_params(tmp_path / "p.json")


UT_TEXT = """\
### a comment
// Maximum size of steps
utwalk_max_step_size_x\t97.5
utwalk_phase_length\t0.0625 // trailing comment
/* block
utwalk_step_height\t1.0
*/
pos_utwalk_phase_length\t0.07
app_utwalk_phase_length\t0.05
getup_parms_stateDown3A1\t30.0
utwalk_shift_amount\t-6.5
"""


def test_ut_loader_on_own_file(tmp_path):
    base = tmp_path / "base.txt"
    base.write_text("utwalk_walk_height\t150\nutwalk_phase_length\t0.38\n")
    path = tmp_path / "t0.txt"
    path.write_text(UT_TEXT)
    p = load_params(path, ut_base=[base])
    assert p.max_step_size_x == 97.5
    assert p.phase_length == 0.0625  # the later file overrides the base
    assert p.walk_height == 150.0
    assert p.step_height == WalkParams().step_height  # commented out
    assert p.shift_amount == -6.5
    assert load_params(path, ut_set="pos").phase_length == 0.07
    assert load_params(path, ut_set="app").phase_length == 0.05


def test_ut_loader_errors(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("utwalk_phase_length\tquick\n")
    with pytest.raises(ValueError, match="non-numeric"):
        load_params(bad)
    bad.write_text("utwalk_no_such_param\t1\n")
    with pytest.raises(ValueError, match="unknown UT walk parameter"):
        load_params(bad)
    bad.write_text("utwalk_phase_length 0.1 0.2\n")
    with pytest.raises(ValueError, match="expected 'key<TAB>value'"):
        load_params(bad)
    with pytest.raises(ValueError, match="unknown UT parameter set"):
        load_params(bad, ut_set="sprint")


@pytest.mark.skipif(not REF_DIR.is_dir(), reason="shared/reference/ut-walk-params not checked out")
def test_ut_loader_on_released_files(tmp_path):
    default = load_params(REF_DIR / "defaultParams.txt")
    assert default.phase_length == pytest.approx(0.38)
    assert default.max_step_size_x == pytest.approx(50.0)
    t0 = load_params(REF_DIR / "defaultParams_t0.txt", ut_base=[REF_DIR / "defaultParams.txt"])
    assert t0.phase_length == pytest.approx(0.06252433781071613)
    assert t0.shift_amount == pytest.approx(-6.28025527312195)
    app = load_params(REF_DIR / "defaultParams_t0.txt", ut_set="app")
    assert app.fraction_still == pytest.approx(0.3462118423649482)
    for t in range(5):
        p = load_params(REF_DIR / f"defaultParams_t{t}.txt", ut_base=[REF_DIR / "defaultParams.txt"])
        out = tmp_path / f"t{t}.toml"
        save_params(p, out)
        assert load_params(out) == p
    t4 = load_params(REF_DIR / "defaultParams_t4.txt")
    assert t4.toe_amplitude != 0.0


def test_vectors_and_bounds():
    names = ["phase_length", "step_height"]
    lo, hi = param_bounds(names)
    p = WalkParams().from_vector(names, [10.0, -5.0])  # clipped into the bounds
    assert (p.phase_length, p.step_height) == (hi[0], lo[1])
    assert list(WalkParams().to_vector(names)) == [0.38, 20.0]
    with pytest.raises(KeyError):
        param_bounds(["nope"])
    with pytest.raises(ValueError):
        WalkParams(phase_length=math.nan)


def test_type_overrides_round_trip_and_apply(tmp_path):
    from walk_engine import WalkEngine

    p = WalkParams(name="o", type_overrides={3: {"phase_length": 0.2}, 4: {"step_height": 33.0}})
    path = tmp_path / "o.toml"
    save_params(p, path)
    assert "[walk.type3]" in path.read_text()
    q = load_params(path)
    assert q == p
    assert q.for_type(3).phase_length == 0.2 and q.for_type(3).type_overrides == {}
    assert q.for_type(0).phase_length == p.phase_length
    assert WalkEngine(4, q).params.step_height == 33.0
    with pytest.raises(ValueError, match="unknown walk parameters"):
        WalkParams(type_overrides={1: {"nope": 1.0}})
    with pytest.raises(ValueError, match="unknown robot type"):
        WalkParams(type_overrides={7: {}})
    with pytest.raises(ValueError, match="must be a table"):
        params_from_toml("[walk]\ntype3 = 1.0\n")


def test_mode_overrides_apply_over_the_type_and_round_trip(tmp_path):
    """[walk.target.typeN] replaces [walk.typeN]'s values only when the walk runs in that mode."""
    from walk_engine import WalkEngine

    p = WalkParams(name="m", type_overrides={1: {"phase_length": 0.2, "step_height": 30.0}},
                   mode_overrides={"target": {1: {"phase_length": 0.06}}})
    path = tmp_path / "m.toml"
    save_params(p, path)
    assert "[walk.target.type1]" in path.read_text()
    q = load_params(path)
    assert q == p
    plain, target = q.for_type(1), q.for_type(1, "target")
    assert (plain.phase_length, plain.step_height) == (0.2, 30.0)
    assert (target.phase_length, target.step_height) == (0.06, 30.0)  # the type's other values stay
    assert target.mode_overrides == {} and target.type_overrides == {}
    assert q.for_type(0, "target").phase_length == p.phase_length  # no type-0 entry: the plain set
    assert WalkEngine(1, q, mode="target").params.phase_length == 0.06
    assert WalkEngine(1, q).params.phase_length == 0.2
    with pytest.raises(ValueError, match="unknown walk mode"):
        WalkParams(mode_overrides={"sprint": {0: {}}})
    with pytest.raises(ValueError, match="unknown walk mode"):
        q.for_type(0, "sprint")
    with pytest.raises(ValueError, match="unknown walk parameters"):
        WalkParams(mode_overrides={"target": {1: {"nope": 1.0}}})
    with pytest.raises(ValueError, match="only"):
        params_from_toml("[walk.target]\nphase_length = 0.1\n")


def test_a_mode_change_of_set_keeps_the_mode():
    """change_params resolves the new set for the engine's mode too (at the next step boundary)."""
    from walk_engine import WalkEngine

    p = WalkParams(mode_overrides={"target": {0: {"step_height": 25.0}}})
    engine = WalkEngine(0, WalkParams(), mode="target")
    engine.change_params(p)  # standing: used at once
    assert engine.params.step_height == 25.0


def test_tune_walk_reads_its_omni_commands():
    from bench import tune_walk

    assert tune_walk.parse_commands(None) == tune_walk.OMNI_COMMANDS
    assert tune_walk.parse_commands("0,0.8,0; -0.6,0,0") == ((0.0, 0.8, 0.0), (-0.6, 0.0, 0.0))
    for bad in ("1,2", "0,0,2", "0,nan,0", ";"):
        with pytest.raises(ValueError):
            tune_walk.parse_commands(bad)


def test_tune_walk_off_course_measures_across_the_command():
    from bench.tune_walk import TrialResult, off_course_m

    def walk(dx, dy):
        return TrialResult(float("nan"), 0.0, 0.0, False, dx, 5.0, dy, 0.0)

    assert off_course_m(walk(0.3, -0.4), (0.0, 0.0, 0.5)) == pytest.approx(0.5)  # a turn on the spot wandered
    assert off_course_m(walk(0.2, 1.0), (0.0, 0.8, 0.0)) == pytest.approx(0.2)  # sideways, 0.2 m forward
    assert off_course_m(walk(-1.0, 0.1), (-0.6, 0.0, 0.0)) == pytest.approx(0.1)
    assert off_course_m(walk(1.0, 1.0), (0.4, 0.3, 0.3)) == 0.0  # curved: no course
