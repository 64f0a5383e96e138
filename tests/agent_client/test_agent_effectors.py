"""agent_client.effectors and the CLI's argument checks."""

import math
import socket
import subprocess
import sys

import pytest

from agent_client.__main__ import EXIT_CONNECT, build_parser, join_signed_values, main
from agent_client.effectors import beam_message, init_message, joint_velocity_message, scene_message
from nao.model import nao_model
from simwire import parse_sexp


def test_scene_messages():
    assert scene_message(3) == "(scene rsg/agent/nao/nao_hetero.rsg 3)"
    assert scene_message(0, use_nao_rsg=True) == "(scene rsg/agent/nao/nao.rsg)"
    with pytest.raises(ValueError):
        scene_message(2, use_nao_rsg=True)


def test_init_and_beam():
    assert init_message(7, "MyTeam") == "(init (unum 7)(teamname MyTeam))"
    assert beam_message(-3.5, 0.0, 90.0) == "(beam -3.5000 0.0000 90.0000)"
    for bad in ("", "a b", "x(y", "tab\t"):
        with pytest.raises(ValueError):
            init_message(1, bad)
    with pytest.raises(ValueError):
        beam_message(math.nan, 0.0, 0.0)


def test_joint_velocities_compact_ordered_and_finite():
    order = nao_model(4).effector_names
    velocities = dict.fromkeys(order, 0.0)
    velocities.update({"he1": 1.23456, "rle3": -0.00001, "lle7": math.nan, "lae2": math.inf})
    text = joint_velocity_message(velocities, order)
    exprs = parse_sexp(text)
    assert [e[0] for e in exprs] == list(order)  # every effector of type 4, in model order
    values = {e[0]: e[1] for e in exprs}
    assert values["he1"] == "1.2346"
    assert values["rle3"] == "0.0000"  # no "-0.0000"
    assert values["lle7"] == "0.0000" and values["lae2"] == "0.0000"  # never send nan/inf
    assert ") (" not in text  # predicates concatenated without separators
    assert text.startswith("(he1 1.2346)(he2 0.0000)")


def test_missing_effector_is_sent_as_zero():
    assert joint_velocity_message({"he1": 0.5}, ["he1", "he2"]) == "(he1 0.5000)(he2 0.0000)"


@pytest.mark.parametrize(
    "argv",
    [
        ["--command", "1,0"],
        ["--command", "2,0,0"],
        ["--command", "a,b,c"],
        ["--beam", "1,2"],
        ["--type", "7"],
        ["--port", "70000"],
        ["--team", "bad name"],
        ["--unum", "-1"],
        ["--count", "0"],
        ["--nao-rsg", "--type", "2"],
    ],
)
def test_bad_arguments_exit_2_with_a_message(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "error" in capsys.readouterr().err


def test_good_arguments_parse():
    argv = join_signed_values(["--command", "-1, 0, -0.5", "--beam", "-2,1,90", "--type", "4"])
    args = build_parser().parse_args(argv)
    assert args.command == (-1.0, 0.0, -0.5) and args.beam == (-2.0, 1.0, 90.0) and args.robot_type == 4


def test_refused_connection_is_a_clear_error(free_port_no_listener):
    proc = subprocess.run([sys.executable, "-m", "agent_client", "--port", str(free_port_no_listener)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == EXIT_CONNECT
    assert "refused" in proc.stderr and "Traceback" not in proc.stderr


def test_unreadable_params_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("walk = [\n")
    for path in (bad, tmp_path / "missing.toml"):
        proc = subprocess.run([sys.executable, "-m", "agent_client", "--params", str(path)],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1
        assert str(path) in proc.stderr and "Traceback" not in proc.stderr


@pytest.fixture
def free_port_no_listener():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
