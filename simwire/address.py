"""Ports and ``HOST:PORT`` endpoints as a user types them: the command lines' one parser.

Each function is an ``argparse`` ``type=`` converter: it returns the value or raises
:class:`argparse.ArgumentTypeError` with a message that says what was wrong (argparse prints it
as the usage error). The agent's and the viewer's command lines both use them.
"""

from __future__ import annotations

import argparse

#: The largest TCP port number.
MAX_PORT = 65535


def _port_number(text: str, lowest: int, what: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port must be an integer, got {text!r}") from None
    if not lowest <= port <= MAX_PORT:
        raise argparse.ArgumentTypeError(f"port must be in {what}, got {port}")
    return port


def port_arg(text: str) -> int:
    """A port to connect to, 1..65535."""
    return _port_number(text, 1, f"1..{MAX_PORT}")


def listen_port_arg(text: str) -> int:
    """A port to listen on, 0..65535 (0: any free port)."""
    return _port_number(text, 0, f"0..{MAX_PORT} (0: any free port)")


def host_port_arg(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets, ``[::1]:3200``) -> (host without brackets, port 1..65535)."""
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT (e.g. 127.0.0.1:3200), got {text!r}")
    return host.strip("[]"), port_arg(port_text)
