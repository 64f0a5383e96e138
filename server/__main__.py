"""``python -m server`` / ``gaitforge-server`` / a link named ``rcssserver3d``: run the server.

Exit codes: 0 after SIGINT/SIGTERM (clean stop), 2 for bad settings (a game log file that
cannot be written included), 3 when a port cannot be bound (taken). Logs go to stderr; stdout gets exactly one line, the
listening addresses.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Sequence

EXIT_OK = 0
EXIT_BAD_SETTINGS = 2
EXIT_CANNOT_BIND = 3


def main(argv: Sequence[str] | None = None) -> int:
    """Parse settings, bind both ports, print the ready line and serve until a signal."""
    from server.config import ConfigError, load_settings

    logging.basicConfig(stream=sys.stderr, level=logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        settings = load_settings(argv, prog=sys.argv[0] if sys.argv else None)
    except ConfigError as exc:
        logging.getLogger("server").error("%s", exc)
        return EXIT_BAD_SETTINGS
    logging.getLogger().setLevel(settings.log_level.upper())

    from server.app import BindError, SimServer
    from server.game_log import GameLogError
    from server.world import PhysicsBuildError

    server = SimServer(settings)

    def stop(signum: int, _frame: object) -> None:
        logging.getLogger("server").info("%s received", signal.Signals(signum).name)
        server.request_stop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        server.bind()
    except BindError as exc:
        logging.getLogger("server").error("%s", exc.strerror)
        return EXIT_CANNOT_BIND
    except GameLogError as exc:
        logging.getLogger("server").error("%s (--game-log)", exc)
        return EXIT_BAD_SETTINGS
    except PhysicsBuildError as exc:
        logging.getLogger("server").error("%s", exc)
        return EXIT_BAD_SETTINGS
    print(server.listening_line(), flush=True)
    server.serve_forever()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
