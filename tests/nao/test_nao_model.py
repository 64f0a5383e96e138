"""The single Nao description against the SimSpark reference numbers."""

import math

import pytest

from nao.model import ROBOT_TYPES, nao_model

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_total_mass_and_joint_count(robot_type):
    model = nao_model(robot_type)
    assert model.total_mass_kg == pytest.approx(4.6071, abs=1e-4)
    assert len(model.joints) == (24 if robot_type == 4 else 22)


def test_type0_geometry_matches_reference_table():
    m = nao_model(0)
    assert m.body("rfoot").pos_m == pytest.approx((0.055, 0.025, -0.375))
    assert m.body("lshank").pos_m == pytest.approx((-0.055, 0.005, -0.28))
    assert m.sole_z_m == pytest.approx(-0.385)
    assert m.joint("rlj4").anchor_m == pytest.approx((0.055, -0.005, -0.235))
    assert m.joint("llj6").anchor_m == pytest.approx((-0.055, -0.005, -0.34))
    assert m.joint("rle1").axis == (-0.7071, 0.0, 0.7071)
    assert m.joint("llj1").axis == (-0.7071, 0.0, -0.7071)
    assert (m.joint("rlj2").min_deg, m.joint("rlj2").max_deg) == (-45, 25)
    assert (m.joint("llj2").min_deg, m.joint("llj2").max_deg) == (-25, 45)
    assert m.joint("he1").max_speed_rps == pytest.approx(6.1395, abs=1e-4)


def test_type_specific_values():
    assert nao_model(3).sole_z_m == pytest.approx(-0.440736848)
    assert nao_model(2).joint("rlj5").max_speed_rps == pytest.approx(8.80667)
    assert nao_model(1).body("relbow").pos_m[1] == pytest.approx(0.12664)
    t4 = nao_model(4)
    assert t4.body("rfoot").pos_m[1] == pytest.approx(0.00724, abs=1e-5)
    assert t4.joint("rlj7").anchor_m[2] == pytest.approx(-0.385)
    assert [e for e in t4.sense_order if e[0] == "FRP"] == [("FRP", "rf"), ("FRP", "rf1"), ("FRP", "lf"), ("FRP", "lf1")]


def test_bodies_listed_after_their_parents():
    for t in ROBOT_TYPES:
        m = nao_model(t)
        seen = {"torso"}
        order = [b.name for b in m.bodies]
        assert order[0] == "torso"
        for j in m.joints:
            assert order.index(j.parent) < order.index(j.child)
            seen.add(j.child)
        assert seen == set(order)


def test_uniform_solid_inertias():
    m = nao_model(0)
    ix, iy, iz = m.body("torso").inertia_diag_kgm2()
    assert ix == pytest.approx(1.2171 / 12 * (0.1**2 + 0.18**2))
    assert m.body("head").inertia_diag_kgm2()[0] == pytest.approx(0.4 * 0.35 * 0.065**2)
    neck = m.body("neck").inertia_diag_kgm2()
    assert neck[0] == neck[1] > neck[2] > 0
    assert math.isclose(m.joint("rlj3").max_rad, math.radians(100))
