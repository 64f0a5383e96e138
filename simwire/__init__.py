"""The SimSpark wire codec: the one implementation that server and agents share.

- :mod:`simwire.framing`: 4-byte big-endian length prefix framing.
- :mod:`simwire.sexp`: ASCII S-expression parsing and SimSpark-style generation.
- :mod:`simwire.address`: ports and ``HOST:PORT`` endpoints as the command lines read them.

This package imports nothing else of gaitforge.
"""

from simwire.framing import DEFAULT_MAX_FRAME_BYTES, FrameDecoder, FrameTooLarge, encode_frame, read_frame
from simwire.sexp import SExpError, fmt2, fmt_fixed, format_sexp, parse_sexp, parse_sexp_tolerant

__all__ = [
    "DEFAULT_MAX_FRAME_BYTES",
    "FrameDecoder",
    "FrameTooLarge",
    "encode_frame",
    "fmt_fixed",
    "read_frame",
    "SExpError",
    "fmt2",
    "format_sexp",
    "parse_sexp",
    "parse_sexp_tolerant",
]
