"""Fairness under a flood: a healthy agent's percept rate alone and while another client floods the agent port.

The bench starts ``python -m server --sync --no-real-time`` on free ports
(:class:`agent_client.local_server.LocalServer`, which dies with the bench), connects one healthy agent
(scene, init, then it answers every perception at once with ``(syn)``) and measures its percepts/s for ``--seconds`` alone. Then a
flooder process connects to the same agent port and sends maximum-size frames (the server's
``--max-frame-bytes``) as fast as the socket takes them for ``--seconds``, reconnecting whenever the
server drops it, while the healthy agent is measured again; then alone once more. The ratio is
the flooded rate over the mean of the two rates alone. On a machine shared with other work the
load drifts within 30 s; ``--segment-s 1`` alternates 1 s alone and 1 s flooded instead (the
flooder disconnects between its segments), which cancels the drift. The flood payload is the most
expensive kind for the server's parser by default: ``(x)(x)(x)...``, an unknown effector per 3 bytes.

Usage: ``.venv/bin/python bench/agent_flood.py [--seconds 10] [--segment-s 1] [--payload unknown|hinge|garbage]``.
Prints both rates, their ratio, and what the flooder managed (bytes sent, connections, drops);
asserts nothing. The issue-14 target: ratio >= 0.80.
"""

from __future__ import annotations

import argparse
import multiprocessing
import selectors
import socket
import sys
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR))
sys.path.insert(0, str(BENCH_DIR.parent))

from server_throughput import SYN, connect_agents  # noqa: E402

from agent_client.launcher import die_with_parent  # noqa: E402
from agent_client.local_server import LocalServer  # noqa: E402
from server.limits import MAX_FRAME_BYTES  # noqa: E402
from simwire import DEFAULT_MAX_FRAME_BYTES, FrameDecoder, encode_frame  # noqa: E402

PAYLOADS = {
    "unknown": b"(x)",
    "hinge": b"(he1 0.1)",
    "garbage": b"a",
}


def healthy_rate(sock: socket.socket, seconds: float) -> float:
    """Answer every perception at once with (syn) for ``seconds``; return perceptions per second."""
    sock.setblocking(False)
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ)
    decoder = FrameDecoder(DEFAULT_MAX_FRAME_BYTES)
    seen = 0
    sock.sendall(SYN)
    t0 = time.perf_counter()
    end = t0 + seconds
    while time.perf_counter() < end:
        for _ in sel.select(1.0):
            frames = decoder.feed(sock.recv(1 << 16))
            for _ in frames:
                sock.sendall(SYN)
            seen += len(frames)
    wall = time.perf_counter() - t0
    sel.close()
    sock.setblocking(True)
    # Let the perception still owed for the last (syn) arrive, so the next run starts in step.
    sock.settimeout(5.0)
    return seen / wall


def flood(port: int, frame_bytes: int, payload: bytes, on: multiprocessing.synchronize.Event,
          stop: multiprocessing.synchronize.Event, out: multiprocessing.Queue[dict]) -> None:
    """While ``on`` is set, send max-size frames, reconnecting after every drop; report what got through."""
    die_with_parent()  # a multiprocessing child: the same rule as every other child process
    body = (payload * (frame_bytes // len(payload) + 1))[:frame_bytes]
    frame = encode_frame(body)
    chunk = frame * max(1, (256 * 1024) // len(frame))
    sent = connections = drops = 0
    while not stop.is_set():
        if not on.wait(0.05):
            continue
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
        except OSError:
            time.sleep(0.01)
            continue
        connections += 1
        s.settimeout(0.05)
        try:
            while on.is_set() and not stop.is_set():
                try:
                    sent += s.send(chunk)
                except TimeoutError:
                    continue  # the server is not reading: throttled
        except OSError:
            drops += 1
        finally:
            s.close()
    out.put({"bytes_sent": sent, "connections": connections, "drops": drops})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="flood time and time alone, s each (default 10)")
    ap.add_argument("--segment-s", type=float, default=0.0,
                    help="alternate alone / flood in segments this long (default 0: alone, flood, alone)")
    ap.add_argument("--payload", choices=sorted(PAYLOADS), default="unknown", help="what the flood frames hold")
    ap.add_argument("--frame-bytes", type=int, default=MAX_FRAME_BYTES,
                    help="flood frame payload size, bytes (default: the server's agent-port limit)")
    ap.add_argument("--server-log", action="store_true", help="print the server's log lines about the flood")
    args = ap.parse_args(argv)

    server = LocalServer(sync=True, real_time=False, extra_args=["--no-beam-noise"]).start()
    port = server.agent_port
    on, stop = multiprocessing.Event(), multiprocessing.Event()
    results: multiprocessing.Queue[dict] = multiprocessing.Queue()
    flooder = multiprocessing.Process(target=flood, args=(port, args.frame_bytes, PAYLOADS[args.payload], on, stop,
                                                          results), daemon=True)
    try:
        (healthy,) = connect_agents(port, 1)
        flooder.start()
        healthy_rate(healthy, 1.0)  # warm-up
        if args.segment_s > 0:
            # Alternating short segments: the machine's own load drifts alike for both rates.
            n = max(1, round(args.seconds / args.segment_s))
            alone_parts, flood_parts = [], []
            for _ in range(n):
                alone_parts.append(healthy_rate(healthy, args.segment_s))
                on.set()
                time.sleep(0.05)  # the flood is under way before the segment starts
                flood_parts.append(healthy_rate(healthy, args.segment_s))
                on.clear()
            alone, flooded = sum(alone_parts) / n, sum(flood_parts) / n
            how = f"{n} alternating segments of {args.segment_s:g} s"
        else:
            alone_before = healthy_rate(healthy, args.seconds)
            on.set()
            time.sleep(0.5)  # the flood is under way before the window starts
            flooded = healthy_rate(healthy, args.seconds)
            on.clear()
            alone_after = healthy_rate(healthy, args.seconds)
            alone = (alone_before + alone_after) / 2
            how = f"alone before {alone_before:.1f}, after {alone_after:.1f}"
        stop.set()
        stats = results.get(timeout=30)
        flooder.join(10)
        healthy.close()
        log_lines = [line for line in server.log_tail(400).splitlines()
                     if "budget" in line or "flooding" in line]
    finally:
        stop.set()
        server.stop()
    if args.server_log:
        print("\n".join(log_lines[:10]))
    print(f"healthy agent alone:          {alone:8.1f} percepts/s ({how})")
    print(f"healthy agent under flood:    {flooded:8.1f} percepts/s")
    print(f"ratio:                        {flooded / alone:8.2f} (target >= 0.80)")
    mb = stats["bytes_sent"] / 1e6
    print(f"flooder ({args.payload}, {args.frame_bytes} B frames, {args.seconds:g} s): {mb:.1f} MB into its socket "
          f"over {stats['connections']} connection(s), {stats['drops']} dropped by the server")
    return 0


if __name__ == "__main__":
    sys.exit(main())
