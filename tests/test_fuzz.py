"""Property-based fuzz tests (hypothesis) of everything that reads client bytes.

The wire codec (framing, S-expressions), the effector parser, the trainer command parser and the
control protocol (codec, envelope, the endpoint's request handling) get random and hostile input;
each must either turn it down with its own error type or produce values within the documented
bounds. A bounded number of examples per test (``FUZZ``) keeps the whole file a few seconds long.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent_client.control import ControlEndpoint
from control_protocol.codec import CodecError, decode, encode
from control_protocol.schema import METHODS, RequestError, parse_request
from server import bounds
from server.effectors import (
    MAX_PREDICATES,
    MAX_PROBLEMS,
    BeamRequest,
    InitRequest,
    JointVelocity,
    SayRequest,
    SceneRequest,
    parse_agent_message,
)
from server.limits import AGENT_MAX_TOKENS
from server.trainer_commands import (
    AgentCommand,
    BallCommand,
    ResetRobotCommand,
    ScoreCommand,
    TimeCommand,
    parse_trainer_commands,
)
from simwire import FrameDecoder, FrameTooLarge, encode_frame, format_sexp, parse_sexp, parse_sexp_tolerant
from simwire.sexp import MAX_DEPTH
from simwire.text import atom_error

#: Examples per property; the file runs in well under 30 s.
FUZZ = settings(max_examples=100, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

# -- strategies ------------------------------------------------------------------------------------------

ATOM_CHARS = st.characters(min_codepoint=0x21, max_codepoint=0x7E, blacklist_characters="()")
atoms = st.text(ATOM_CHARS, min_size=1, max_size=12)
trees = st.recursive(atoms, lambda kids: st.lists(kids, max_size=5), max_leaves=30)
#: Numbers as a hostile client writes them: huge, tiny, signed, nan/inf, garbage.
number_tokens = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**20, max_value=10**20).map(str),
    st.sampled_from(["nan", "-inf", "inf", "1e160", "-1e308", "0x10", "1e", ".", "", "--1", "١"]),
)


def sexp_text(names: list[str]) -> st.SearchStrategy[str]:
    """Text made of predicates with the given names, random numbers, nesting and stray parentheses."""
    leaf = st.one_of(number_tokens.filter(bool), atoms, st.sampled_from(names))
    node = st.recursive(leaf, lambda kids: st.tuples(st.sampled_from(names), st.lists(kids, max_size=5)).map(
        lambda t: "(" + " ".join([t[0], *t[1]]) + ")"), max_leaves=25)
    noise = st.sampled_from(["(", ")", " ", "\n", "\x00", "\xe9", "(((((", ")))"])
    return st.lists(st.one_of(node, noise), max_size=12).map("".join)


# -- wire codec: framing ---------------------------------------------------------------------------------

@FUZZ
@given(st.lists(st.binary(max_size=300), max_size=8), st.lists(st.integers(1, 64), min_size=1, max_size=20))
def test_frames_survive_any_chunking(payloads: list[bytes], cuts: list[int]) -> None:
    stream = b"".join(encode_frame(p) for p in payloads)
    dec = FrameDecoder(max_frame_bytes=300)
    out: list[bytes] = []
    pos, k = 0, 0
    while pos < len(stream):
        step = cuts[k % len(cuts)]
        out += dec.feed(stream[pos:pos + step])
        pos, k = pos + step, k + 1
    assert out == payloads and dec.pending_bytes == 0


@FUZZ
@given(st.lists(st.binary(max_size=200), max_size=10))
def test_arbitrary_bytes_give_frames_within_the_limit_or_frame_too_large(chunks: list[bytes]) -> None:
    dec = FrameDecoder(max_frame_bytes=100)
    try:
        for chunk in chunks:
            assert all(len(f) <= 100 for f in dec.feed(chunk))
    except FrameTooLarge:
        pass


# -- wire codec: S-expressions ---------------------------------------------------------------------------

def _depth(expr: object) -> int:
    depth, stack = 0, [(expr, 0)]
    while stack:
        e, d = stack.pop()
        if isinstance(e, list):
            depth = max(depth, d + 1)
            stack.extend((c, d + 1) for c in e)
    return depth


@FUZZ
@given(st.text(alphabet=st.sampled_from("() \tab1.-\n\xe9"), max_size=400), st.integers(1, 80))
def test_parser_never_raises_and_respects_its_limits(text: str, max_tokens: int) -> None:
    exprs, error = parse_sexp_tolerant(text, max_depth=8, max_tokens=max_tokens)
    assert error is None or isinstance(error, str)
    assert all(isinstance(e, list) and _depth(e) <= 8 for e in exprs)
    assert sum(len(format_sexp(e).replace("(", " ( ").replace(")", " ) ").split()) for e in exprs) <= max_tokens


@FUZZ
@given(st.lists(trees.filter(lambda t: isinstance(t, list)), max_size=4))
def test_format_then_parse_gives_the_same_expressions(exprs: list) -> None:
    assert parse_sexp("".join(format_sexp(e) for e in exprs)) == exprs


def test_deep_nesting_is_refused_without_recursion() -> None:
    exprs, error = parse_sexp_tolerant("(a)" + "(" * 100_000 + ")" * 100_000)
    assert exprs == [["a"]] and error is not None and f"deeper than {MAX_DEPTH}" in error


# -- the effector parser ---------------------------------------------------------------------------------

EFFECTOR_NAMES = ["he1", "lae3", "rle6", "lle7", "syn", "scene", "init", "beam", "say", "pass", "unum", "teamname",
                  "rsg/agent/nao/nao_hetero.rsg", "x"]


@FUZZ
@given(sexp_text(EFFECTOR_NAMES))
def test_effector_parser_turns_down_or_bounds_everything(text: str) -> None:
    msg = parse_agent_message(text, max_tokens=AGENT_MAX_TOKENS)
    assert len(msg.actions) <= MAX_PREDICATES
    assert len(msg.problems) <= MAX_PROBLEMS + 3  # + malformed, too many, "more problems"
    for action in msg.actions:
        if isinstance(action, JointVelocity):
            assert math.isfinite(action.velocity_rps)
        elif isinstance(action, BeamRequest):
            assert abs(action.x_m) <= bounds.MAX_POSITION_XY_M and abs(action.y_m) <= bounds.MAX_POSITION_XY_M
            assert abs(action.rot_deg) <= bounds.MAX_ANGLE_DEG
        elif isinstance(action, InitRequest):
            assert 0 <= action.unum <= 11
            assert action.team_name is None or atom_error(action.team_name, "team name", 32) is None
        elif isinstance(action, SayRequest):
            assert atom_error(action.message, "say message", 20) is None
        elif isinstance(action, SceneRequest):
            assert action.robot_type in range(5)


# -- the trainer command parser --------------------------------------------------------------------------

TRAINER_NAMES = ["agent", "ball", "pos", "vel", "move", "unum", "team", "Left", "Right", "battery", "temperature",
                 "time", "score", "left", "right", "gfReset", "yaw", "joints", "rlj3", "playMode", "PlayOn",
                 "kickOff", "select", "kill", "repos", "dropBall", "reqfullstate", "getAck"]


def _in_position_bounds(xyz: tuple[float, ...]) -> bool:
    return (all(math.isfinite(c) for c in xyz) and abs(xyz[0]) <= bounds.MAX_POSITION_XY_M
            and abs(xyz[1]) <= bounds.MAX_POSITION_XY_M and 0 <= xyz[2] <= bounds.MAX_POSITION_Z_M)


@FUZZ
@given(sexp_text(TRAINER_NAMES))
def test_trainer_parser_turns_down_or_bounds_everything(text: str) -> None:
    commands, errors = parse_trainer_commands(text)
    assert all(isinstance(e, str) and len(e) < 1000 for e in errors)
    for cmd in commands:
        if isinstance(cmd, BallCommand):
            assert cmd.pos_m is None or _in_position_bounds(cmd.pos_m)
            assert cmd.vel_mps is None or all(abs(v) <= bounds.MAX_BALL_SPEED_MPS for v in cmd.vel_mps)
        elif isinstance(cmd, AgentCommand):
            assert cmd.pos_m is None or _in_position_bounds(cmd.pos_m)
            assert cmd.move is None or (_in_position_bounds(cmd.move[:3]) and abs(cmd.move[3]) <= 360)
            for value in (cmd.battery, cmd.temperature):
                assert value is None or 0 <= value <= bounds.MAX_BATTERY
            assert cmd.player is None or 1 <= cmd.player.unum <= 11
        elif isinstance(cmd, ResetRobotCommand):
            assert _in_position_bounds(cmd.pos_m) and abs(cmd.model_yaw_deg) <= 360
            assert all(math.isfinite(v) for v in cmd.joint_deg.values())
        elif isinstance(cmd, TimeCommand):
            assert 0 <= cmd.game_time_s <= bounds.MAX_GAME_TIME_S
        elif isinstance(cmd, ScoreCommand):
            assert 0 <= cmd.left <= bounds.MAX_SCORE and 0 <= cmd.right <= bounds.MAX_SCORE


# -- the control protocol --------------------------------------------------------------------------------

msgpack_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=False),
              st.text(max_size=20), st.binary(max_size=20)),
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=20)
arrays = st.builds(lambda shape, dtype, seed: np.random.default_rng(seed).integers(0, 100, shape).astype(dtype),
                   st.lists(st.integers(0, 4), max_size=3), st.sampled_from(["<f8", "<f4", "<i4", "|u1", "|b1"]),
                   st.integers(0, 1000))


@FUZZ
@given(st.binary(max_size=300))
def test_decode_of_arbitrary_bytes_is_an_object_or_a_codec_error(data: bytes) -> None:
    try:
        decode(data)
    except CodecError:
        pass


@FUZZ
@given(st.binary(max_size=60), st.sampled_from([0, 1, 2, 5, 127]))
def test_hostile_array_payloads_are_codec_errors(payload: bytes, code: int) -> None:
    data = msgpack.packb(msgpack.ExtType(code, payload))
    try:
        value = decode(data)
    except CodecError:
        return
    assert isinstance(value, np.ndarray)


@FUZZ
@given(msgpack_values, st.lists(arrays, max_size=3))
def test_encode_decode_round_trip(value: object, arrs: list[np.ndarray]) -> None:
    got = decode(encode({"v": value, "a": arrs}))
    assert got["v"] == value
    for a, b in zip(arrs, got["a"]):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


@FUZZ
@given(st.one_of(msgpack_values, st.fixed_dictionaries(
    {"v": st.sampled_from([1, 2, None]), "id": st.one_of(st.integers(), st.text(max_size=3)),
     "method": st.one_of(st.sampled_from(METHODS), st.text(max_size=10)), "params": msgpack_values})))
def test_parse_request_of_any_object_is_a_request_or_a_request_error(obj: object) -> None:
    try:
        request_id, method, params = parse_request(obj)
    except RequestError:
        return
    assert isinstance(request_id, int) and method in METHODS and isinstance(params, dict)


@pytest.fixture(scope="module")
def endpoint() -> Iterator[ControlEndpoint]:
    def handler(method: str, params: dict) -> object:
        if "boom" in params:
            raise ZeroDivisionError("a worker bug")
        return {"method": method, "n": len(params)}

    ep = ControlEndpoint("tcp://127.0.0.1:0", handler)
    try:
        yield ep
    finally:
        ep.close()


@FUZZ
@given(body=st.one_of(st.binary(max_size=200), msgpack_values.map(msgpack.packb), st.fixed_dictionaries(
    {"v": st.just(1), "id": st.integers(0, 100), "method": st.sampled_from(METHODS),
     "params": st.dictionaries(st.sampled_from(["boom", "x"]), msgpack_values, max_size=2)}).map(msgpack.packb)))
def test_endpoint_answers_every_body_with_one_reply(endpoint: ControlEndpoint, body: bytes) -> None:
    reply = decode(endpoint.handle_body(body))
    assert reply["v"] == 1 and isinstance(reply["ok"], bool)
    if not reply["ok"]:
        assert reply["error"]["kind"] in {"bad_request", "bad_method", "bad_params", "internal"}
