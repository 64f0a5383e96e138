"""The one text rule for names and messages that travel as S-expression atoms.

A SimSpark atom may not hold whitespace or parentheses, and everything on the
wire is ASCII: so a team name (``init``), a ``say`` message and any other name a
client hands in must be 1..N characters from ``!`` (0x21) to ``~`` (0x7E), minus
``(`` and ``)``. Both sides use this rule: the agent before it sends, the server
where the text enters (and drops what breaks it with a clear reason).

:func:`clip` shortens client text for log lines, so no log line carries more
than a bounded piece of what a client sent.
"""

from __future__ import annotations

#: Longest team name accepted, characters. SimSpark sets none; real team names are under 20
#: ("UTAustinVilla_Base", "FCPortugal3D") and every other robot's See carries the name once
#: per visible player, so a long one multiplies into everybody's perceptions.
MAX_NAME_CHARS = 32
#: Longest piece of client text a log line quotes, characters.
LOG_CLIP_CHARS = 80


def atom_error(text: object, what: str, max_chars: int) -> str | None:
    """Why ``text`` is not a legal atom of at most ``max_chars`` characters (``None`` if it is)."""
    if not isinstance(text, str):
        return f"{what} must be text"
    if not text:
        return f"empty {what}"
    if len(text) > max_chars:
        return f"{what} longer than {max_chars} characters ({len(text)})"
    for ch in text:
        if not ("!" <= ch <= "~") or ch in "()":
            return f"illegal character {ch!r} in {what} (allowed: ASCII 0x21..0x7E except parentheses)"
    return None


def check_name(text: object, what: str = "team name", max_chars: int = MAX_NAME_CHARS) -> str:
    """Return ``text`` if it is a legal name, else raise ValueError with the reason."""
    error = atom_error(text, what, max_chars)
    if error is not None:
        raise ValueError(f"{error}: {clip(str(text))!r}" if isinstance(text, str) and text else error)
    return text  # type: ignore[return-value]


def clip(text: str, limit: int = LOG_CLIP_CHARS) -> str:
    """``text`` cut to ``limit`` characters for a log line, saying how much was left out."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}...[{len(text) - limit} more]"
