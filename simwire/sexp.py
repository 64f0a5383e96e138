"""ASCII S-expressions as SimSpark's sfsexp parser reads them and its generator writes them.

Parsed expressions are nested Python lists whose leaves are ``str`` atoms:
``"(HJ (n hj1) (ax 1.50))"`` parses to ``[["HJ", ["n", "hj1"], ["ax", "1.50"]]]``.
Numbers stay strings: the caller converts them where it knows the type.
"""

from __future__ import annotations

import math
from typing import Union

SExp = Union[str, list["SExp"]]

_DELIMS = frozenset("() \t\r\n")


class SExpError(ValueError):
    """The text is not a well-formed sequence of S-expressions."""


def parse_sexp(text: str) -> list[SExp]:
    """Parse every top-level expression of ``text``; raise :class:`SExpError` if malformed."""
    exprs, error = parse_sexp_tolerant(text)
    if error is not None:
        raise SExpError(error)
    return exprs


def parse_sexp_tolerant(text: str) -> tuple[list[SExp], str | None]:
    """Parse ``text`` the way SimSpark's server does and report what went wrong.

    Returns ``(expressions, error)``. Expressions complete before a problem are
    kept; an unmatched ``)`` aborts the rest of the text; an unterminated list
    at the end is dropped. ``error`` is ``None`` for well-formed text.
    """
    result: list[SExp] = []
    stack: list[list[SExp]] = []
    i = 0
    n = len(text)
    while i < n:
        ch = text[i]
        if ch == "(":
            new: list[SExp] = []
            if stack:
                stack[-1].append(new)
            stack.append(new)
            i += 1
        elif ch == ")":
            if not stack:
                return result, f"unmatched ')' at offset {i}"
            done = stack.pop()
            if not stack:
                result.append(done)
            i += 1
        elif ch in " \t\r\n":
            i += 1
        else:
            j = i
            while j < n and text[j] not in _DELIMS:
                j += 1
            atom = text[i:j]
            if stack:
                stack[-1].append(atom)
            # Top-level atoms are skipped, as sfsexp's consumer does.
            i = j
    if stack:
        return result, "unterminated expression at end of message"
    return result, None


def fmt2(value: float) -> str:
    """Fixed-point with 2 decimals, SimSpark's perceptor number format (``nan`` kept)."""
    if math.isnan(value):
        return "nan"
    return f"{value:.2f}"


def format_sexp(expr: SExp) -> str:
    """Write an expression with single spaces between elements: ``(a b (c d))``."""
    if isinstance(expr, str):
        return expr
    return "(" + " ".join(format_sexp(e) for e in expr) + ")"
