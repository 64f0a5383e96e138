"""agent_client.launcher without a server: child failures reach the launcher's exit code."""

import socket
import subprocess
import sys

from agent_client.__main__ import EXIT_CONNECT, _child_args, build_parser


def test_children_get_consecutive_unums_and_separated_beams():
    args = build_parser().parse_args(["--count", "3", "--unum", "5", "--beam=-4,2,0", "--team", "T", "--cycles", "7"])
    children = [_child_args(args, 5 + i, i) for i in range(3)]
    unums = [c[c.index("--unum") + 1] for c in children]
    beams = [c[c.index("--beam") + 1] for c in children]
    assert unums == ["5", "6", "7"]
    assert beams == ["-4.0,2.0,0.0", "-4.0,0.5,0.0", "-4.0,-1.0,0.0"]
    assert all("--count" not in c and c[c.index("--cycles") + 1] == "7" for c in children)


def test_failing_children_give_a_failing_exit_code():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.run([sys.executable, "-m", "agent_client", "--count", "2", "--port", str(port)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == EXIT_CONNECT
    assert proc.stderr.count("refused") == 2
