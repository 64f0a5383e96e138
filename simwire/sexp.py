"""ASCII S-expressions as SimSpark's sfsexp parser reads them and its generator writes them.

Parsed expressions are nested Python lists whose leaves are ``str`` atoms:
``"(HJ (n hj1) (ax 1.50))"`` parses to ``[["HJ", ["n", "hj1"], ["ax", "1.50"]]]``.
Numbers stay strings: the caller converts them where it knows the type.
"""

from __future__ import annotations

import math
import re

SExp = str | list["SExp"]

#: An S-expression token: a parenthesis or a run of anything but parentheses and whitespace.
_TOKEN = re.compile(r"[()]|[^()\s]+")
#: Deepest list nesting read by default. SimSpark's perceptions nest 4 levels, gaitforge's monitor
#: messages 6; a deeper list is hostile input (and would make recursive consumers overflow).
MAX_DEPTH = 64


class SExpError(ValueError):
    """The text is not a well-formed sequence of S-expressions."""


def parse_sexp(text: str, max_depth: int = MAX_DEPTH) -> list[SExp]:
    """Parse every top-level expression of ``text``; raise :class:`SExpError` if malformed."""
    exprs, error = parse_sexp_tolerant(text, max_depth=max_depth)
    if error is not None:
        raise SExpError(error)
    return exprs


def parse_sexp_tolerant(text: str, *, max_depth: int = MAX_DEPTH,
                        max_tokens: int | None = None) -> tuple[list[SExp], str | None]:
    """Parse ``text`` the way SimSpark's server does and report what went wrong.

    Returns ``(expressions, error)``. Expressions complete before a problem are
    kept; an unmatched ``)`` aborts the rest of the text; an unterminated list
    at the end is dropped. ``error`` is ``None`` for well-formed text.

    Limits (each aborts the rest of the text with an error, like an unmatched ``)``):
    lists nested deeper than ``max_depth``, and more than ``max_tokens`` tokens
    (parentheses and atoms; ``None`` = no limit), so hostile text costs a bounded
    amount of work.
    """
    result: list[SExp] = []
    stack: list[list[SExp]] = []
    # One regex pass over the text is ~2x faster than walking it character by character,
    # and the perception parser runs every 20 ms in every agent.
    for count, match in enumerate(_TOKEN.finditer(text), 1):
        if max_tokens is not None and count > max_tokens:
            return result, f"more than {max_tokens} tokens; the rest of the message is ignored"
        token = match.group()
        if token == "(":
            if len(stack) >= max_depth:
                return result, f"lists nested deeper than {max_depth} levels at offset {match.start()}"
            new: list[SExp] = []
            if stack:
                stack[-1].append(new)
            stack.append(new)
        elif token == ")":
            if not stack:
                return result, f"unmatched ')' at offset {match.start()}"
            done = stack.pop()
            if not stack:
                result.append(done)
        elif stack:
            stack[-1].append(token)
        # Top-level atoms are skipped, as sfsexp's consumer does.
    if stack:
        return result, "unterminated expression at end of message"
    return result, None


def finite_number(atom: SExp) -> float:
    """The finite number an atom spells; ``ValueError`` saying why for a list, a non-number, inf or nan."""
    from simwire.text import clip  # text has no imports of its own; kept local to show the direction

    if not isinstance(atom, str):
        raise ValueError(f"must be a number, got {clip(format_sexp(atom))!r}")
    try:
        value = float(atom)
    except ValueError:
        raise ValueError(f"must be a number, got {clip(atom)!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"must be finite, got {clip(atom)!r}")
    return value


def fmt_fixed(value: float, decimals: int) -> str:
    """Fixed-point with ``decimals`` decimals, SimSpark's perceptor number format (``nan`` kept)."""
    if math.isnan(value):
        return "nan"
    return f"{value:.{decimals}f}"


def fmt2(value: float) -> str:
    """Fixed-point with 2 decimals, rcssserver3d's perceptor number format (``nan`` kept)."""
    return fmt_fixed(value, 2)


def format_sexp(expr: SExp) -> str:
    """Write an expression with single spaces between elements: ``(a b (c d))``."""
    if isinstance(expr, str):
        return expr
    return "(" + " ".join(format_sexp(e) for e in expr) + ")"
