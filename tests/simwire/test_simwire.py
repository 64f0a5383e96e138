"""The shared wire codec: framing and S-expressions."""

import pytest

from simwire import FrameDecoder, FrameTooLarge, encode_frame, fmt2, format_sexp, parse_sexp, parse_sexp_tolerant
from simwire.sexp import SExpError

pytestmark = pytest.mark.fast


def test_frame_prefix_is_big_endian_payload_length():
    assert encode_frame("(syn)") == b"\x00\x00\x00\x05(syn)"


def test_decoder_buffers_partial_frames_and_splits_several():
    dec = FrameDecoder()
    data = encode_frame("(a)") + encode_frame("(bb)")
    assert dec.feed(data[:5]) == []
    assert dec.feed(data[5:]) == [b"(a)", b"(bb)"]
    assert dec.pending_bytes == 0


def test_decoder_rejects_oversized_frame():
    dec = FrameDecoder(max_frame_bytes=10)
    with pytest.raises(FrameTooLarge):
        dec.feed(b"\x00\x00\x01\x00")


def test_parse_nested_predicates():
    assert parse_sexp("(HJ (n hj1) (ax 1.50))(syn)") == [["HJ", ["n", "hj1"], ["ax", "1.50"]], ["syn"]]


def test_unmatched_close_keeps_what_came_before():
    exprs, err = parse_sexp_tolerant("(he1 1)) (he2 2)")
    assert exprs == [["he1", "1"]]
    assert "unmatched" in err


def test_unterminated_list_is_dropped():
    exprs, err = parse_sexp_tolerant("(he1 1)(he2 2")
    assert exprs == [["he1", "1"]]
    assert err is not None
    with pytest.raises(SExpError):
        parse_sexp("(he2 2")


def test_top_level_atoms_skipped():
    assert parse_sexp("junk (syn) more") == [["syn"]]


def test_number_format_matches_simspark():
    assert fmt2(0.5729) == "0.57"
    assert fmt2(-0.001) == "-0.00"
    assert fmt2(float("nan")) == "nan"
    assert format_sexp(["GYR", ["n", "torso"], ["rt", "0.00", "1.00", "2.00"]]) == "(GYR (n torso) (rt 0.00 1.00 2.00))"
