"""``python -m viewer``: watch a gaitforge game in a browser, live or from a game log.

    python -m viewer --server 127.0.0.1:3200        # live, from a server's monitor port
    python -m viewer --log game.log.gz               # replay a game log (play / pause / seek / speed)

It prints the URL to open. It binds 127.0.0.1 (``--bind`` to change); from another machine, forward
the port over ssh: ``ssh -L 8080:127.0.0.1:8080 HOST`` and open http://localhost:8080/ there.

Exit codes: 0 stopped (Ctrl-C, SIGTERM); 2 bad arguments, an unreadable log or a port in use;
3 the websockets package is missing (install the ``viewer`` extra).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import time
from collections.abc import Sequence

from simwire.address import host_port_arg, listen_port_arg

EXIT_OK, EXIT_USAGE, EXIT_MISSING = 0, 2, 3
DEFAULT_HTTP_PORT = 8080

log = logging.getLogger("viewer")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m viewer",
                                 description="Watch a gaitforge game in a browser, live or from a game log.",
                                 epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--server", type=host_port_arg, metavar="HOST:PORT",
                     help="live: a server's monitor port, e.g. 127.0.0.1:3200")
    src.add_argument("--log", metavar="FILE", help="replay a game log (.gz / .bz2 too)")
    ap.add_argument("--bind", default="127.0.0.1", help="address to serve the page on (default %(default)s)")
    ap.add_argument("--http-port", type=listen_port_arg, default=DEFAULT_HTTP_PORT, metavar="PORT",
                    help="port of the page and its websocket (default %(default)s; 0 = any free port)")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    if not args.verbose:
        logging.getLogger("websockets").setLevel(logging.WARNING)  # a line per page otherwise
    try:
        from viewer import web
    except ModuleNotFoundError as exc:
        if exc.name != "websockets":
            raise
        print("error: the viewer needs the websockets package: pip install 'gaitforge[viewer]'", file=sys.stderr)
        return EXIT_MISSING
    source: web.LiveSource | web.ReplaySource
    if args.log:
        started = time.monotonic()
        try:
            replay = web.ReplayLog.read(args.log, progress=lambda n: log.info("read %d lines of %s", n, args.log))
        except web.LogError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        print(f"read {args.log}: {len(replay.frames)} frames, {replay.duration_s:.1f} s of play"
              f"{f', {replay.skipped_lines} unreadable lines skipped' if replay.skipped_lines else ''} "
              f"in {time.monotonic() - started:.1f} s", file=sys.stderr)
        source = web.ReplaySource(replay)
    else:
        host, port = args.server
        source = web.LiveSource(host, port)
    def announce(port: int) -> None:
        what = f"live from {source.name}" if isinstance(source, web.LiveSource) else f"replay of {source.name}"
        print(f"gaitforge viewer: open {web.page_url(args.bind, port)} ({what})", flush=True)
        if web.is_loopback_bind(args.bind):
            print(f"  from another machine: ssh -L {port}:127.0.0.1:{port} <this host>, then open "
                  f"http://localhost:{port}/", flush=True)

    try:
        asyncio.run(web.run_viewer(source, args.bind, args.http_port, announce))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f"error: cannot serve on {args.bind}:{args.http_port}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
