"""simwire.address: the command lines' port and HOST:PORT parsers, and the usage errors they give."""

from __future__ import annotations

import argparse

import pytest

from simwire.address import host_port_arg, listen_port_arg, port_arg

pytestmark = pytest.mark.fast


def test_ports() -> None:
    assert port_arg("3100") == 3100
    assert port_arg("65535") == 65535
    assert listen_port_arg("0") == 0
    for text, message in (("0", "port must be in 1..65535, got 0"), ("65536", "1..65535, got 65536"),
                          ("x1", "port must be an integer, got 'x1'")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            port_arg(text)
    with pytest.raises(argparse.ArgumentTypeError, match=r"0\.\.65535 \(0: any free port\), got -1"):
        listen_port_arg("-1")


def test_host_port() -> None:
    assert host_port_arg("127.0.0.1:3200") == ("127.0.0.1", 3200)
    assert host_port_arg("[::1]:3200") == ("::1", 3200)
    for text in ("3200", ":3200", "localhost"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected HOST:PORT"):
            host_port_arg(text)
    with pytest.raises(argparse.ArgumentTypeError, match="port must be in 1..65535, got 0"):
        host_port_arg("localhost:0")


def test_argparse_prints_the_message(capsys: pytest.CaptureFixture[str]) -> None:
    from viewer.__main__ import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["--server", "127.0.0.1:99999"])
    assert "port must be in 1..65535, got 99999" in capsys.readouterr().err
