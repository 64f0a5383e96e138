"""``python -m agent_client`` / ``gaitforge-agent``: one Nao agent, or ``--count N`` of them.

Exit codes: 0 done (``--cycles`` reached, Ctrl-C, SIGTERM); 2 bad arguments;
3 the server could not be reached; 4 the server disconnected; 5 the server
refused init; 1 anything else.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
from collections.abc import Callable, Sequence

from agent_client.agent import AgentConfig, HandshakeError, NaoAgent, default_beam
from agent_client.connection import AgentConnectionError, ServerDisconnected
from agent_client.effectors import validate_team_name
from agent_client.perception import Perception
from simwire.address import port_arg

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_CONNECT = 3
EXIT_DISCONNECT = 4
EXIT_HANDSHAKE = 5

log = logging.getLogger("agent_client")

#: Seconds the CLI's agent stands after its beam before walking (see AgentConfig.stand_after_beam_s).
CLI_STAND_AFTER_BEAM_S = 1.0


def _floats(text: str, count: int, what: str) -> tuple[float, ...]:
    parts = list(text.replace(" ", "").split(","))
    if len(parts) != count:
        raise argparse.ArgumentTypeError(f"{what} needs {count} comma-separated numbers, got {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} needs numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what} values must be finite, got {text!r}")
    return values


def _command(text: str) -> tuple[float, float, float]:
    values = _floats(text, 3, "--command VX,VY,TURN")
    if any(abs(v) > 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"--command values are fractions of the maximum step, in [-1, 1]: {text!r}")
    return values  # type: ignore[return-value]


def _beam(text: str) -> tuple[float, float, float]:
    return _floats(text, 3, "--beam X,Y,ROT")  # type: ignore[return-value]


def _target(text: str) -> tuple[float, ...]:
    """``X,Y`` or ``X,Y,THETA`` (m, m, deg, team frame)."""
    if text.count(",") not in (1, 2):
        raise argparse.ArgumentTypeError(f"--target X,Y[,THETA] needs 2 or 3 comma-separated numbers, got {text!r}")
    return _floats(text, text.count(",") + 1, "--target X,Y[,THETA]")


def _team(text: str) -> str:
    try:
        return validate_team_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="gaitforge-agent",
        description="A Nao agent for a SimSpark-compatible server (gaitforge's or rcssserver3d).",
    )
    ap.add_argument("--host", default="127.0.0.1", help="server host (default %(default)s)")
    ap.add_argument("--port", type=port_arg, default=3100, help="server agent port (default %(default)s)")
    ap.add_argument("--team", type=_team, default="gaitforge", help="team name (default %(default)s)")
    ap.add_argument("--unum", type=_nonneg_int, default=None,
                    help="uniform number; 0 lets the server choose (default 0; with --count: 1..N)")
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0, metavar="{0..4}",
                    help="Nao robot type (default %(default)s)")
    ap.add_argument("--nao-rsg", action="store_true",
                    help="type 0 only: request rsg/agent/nao/nao.rsg instead of nao_hetero.rsg 0")
    ap.add_argument("--params", metavar="FILE", default=None,
                    help="walk parameter file (TOML or UT key/value .txt); default: the engine's set")
    ap.add_argument("--command", type=_command, default=(0.0, 0.0, 0.0), metavar="VX,VY,TURN",
                    help="walk command as fractions of the maximum step sizes (default 0,0,0: stand)")
    ap.add_argument("--target", type=_target, default=None, metavar="X,Y[,THETA]",
                    help="walk to this field pose (team frame, m, m, final heading deg; no THETA: any heading) on "
                         "the agent's own vision localization, then stand (agent_client/target_walk.py); "
                         "replaces --command")
    ap.add_argument("--beam", type=_beam, default=None, metavar="X,Y,ROT",
                    help="beam pose in the team frame, m, m, deg (default: own half, one spot per unum)")
    ap.add_argument("--cycles", type=_nonneg_int, default=None, metavar="N",
                    help="stop after N cycles following the handshake (default: run until stopped)")
    ap.add_argument("--count", type=int, default=1, metavar="N",
                    help="run N agents as separate processes, unums --unum..--unum+N-1 (default 1)")
    ap.add_argument("--servo-gain", type=float, default=None, metavar="K",
                    help="servo P gain, rad/s per degree of error (default: the walk engine's, 0.15)")
    ap.add_argument("--servo-predict", action="store_true",
                    help="servo works on the angle predicted after the pending command (the 2-cycle delay)")
    ap.add_argument("--no-get-up", action="store_true",
                    help="do not stand up again after a fall (the get-up is on by default; --control workers "
                         "never get up: a fall ends their episode)")
    ap.add_argument("--no-heading-hold", action="store_true",
                    help="walk --command open loop: no turn correction (by default a translation command with "
                         "TURN 0 holds the heading, and forward or backwards the line, it started on, steered on "
                         "the agent's own vision localization; agent_client/heading_hold.py)")
    ap.add_argument("--recv-timeout", type=float, default=30.0, metavar="S",
                    help="give up when the server sends nothing for S seconds (default %(default)s)")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    # Trainer control (issue #5, agent_client/worker.py): serve Connect/Reset/Step/... instead of walking.
    ap.add_argument("--control", metavar="ADDR", default=None,
                    help="serve the control protocol on a zmq address, e.g. tcp://127.0.0.1:0 (0: a free port)")
    ap.add_argument("--monitor-port", type=port_arg, default=None, metavar="PORT",
                    help="with --control: the server's monitor port, for one-cycle gfReset resets")
    ap.add_argument("--reset-mode", choices=("auto", "trainer", "reconnect"), default="auto",
                    help="with --control: how Reset puts the robot back (default %(default)s)")
    ap.add_argument("--connect-now", action="store_true", help="with --control: connect to the server at start")
    return ap


def _child_args(args: argparse.Namespace, unum: int, index: int) -> list[str]:
    out = ["--host", args.host, "--port", str(args.port), "--team", args.team, "--unum", str(unum),
           "--type", str(args.robot_type), "--command", ",".join(repr(v) for v in args.command),
           "--recv-timeout", repr(args.recv_timeout)]
    if args.nao_rsg:
        out.append("--nao-rsg")
    if args.servo_gain is not None:
        out += ["--servo-gain", repr(args.servo_gain)]
    if args.servo_predict:
        out.append("--servo-predict")
    if args.no_get_up:
        out.append("--no-get-up")
    if args.no_heading_hold:
        out.append("--no-heading-hold")
    if args.target is not None:
        out += ["--target", ",".join(repr(v) for v in args.target)]
    if args.params:
        out += ["--params", args.params]
    if args.beam is not None:
        x, y, rot = args.beam
        out += ["--beam", f"{x!r},{y - 1.5 * index!r},{rot!r}"]  # keep the robots apart
    if args.cycles is not None:
        out += ["--cycles", str(args.cycles)]
    if args.verbose:
        out.append("-v")
    return out


def _target_walker(agent: NaoAgent, target: tuple[float, ...]) -> Callable[[NaoAgent, Perception], bool]:
    """The per-cycle hook that walks to ``target`` on the agent's own estimate, logging arrival once."""
    from agent_client.localization import VisionLocalizationSource
    from agent_client.target_walk import TargetPose, TargetWalkController, TargetWalker

    source = VisionLocalizationSource.for_robot_type(agent.config.robot_type)
    source.reset(agent.config.beam if agent.config.beam is not None else default_beam(agent.unum or 1))
    walker = TargetWalker(source, TargetWalkController(TargetPose(*target)))
    logged = False

    def on_cycle(a: NaoAgent, perception: Perception) -> bool:
        nonlocal logged
        walker.on_cycle(a, perception)
        if walker.arrived != logged:
            logged = walker.arrived
            pose = walker.pose
            where = "" if pose is None else f" (estimate {pose.pos_m[0]:.2f}, {pose.pos_m[1]:.2f}, {pose.heading_deg:.1f} deg)"
            log.info("%s target %s%s", "at" if logged else "left", target, where)
        return True

    return on_cycle


class _Terminated(BaseException):
    """SIGTERM, raised wherever the agent is. A BaseException like KeyboardInterrupt, so that no
    ``except Exception`` on the way (the perception parser keeps going after odd input) swallows it."""


def agent_config(args: argparse.Namespace) -> AgentConfig:
    """The walking agent's configuration from parsed CLI arguments: get-up on, heading hold on unless
    ``--no-heading-hold`` (with ``--target`` the target walker steers, so no hold, and the walk uses
    the parameter set's "target" mode), and 1 s of standing after the beam before the command walks."""
    return AgentConfig(
        host=args.host, port=args.port, team=args.team, unum=args.unum or 0, robot_type=args.robot_type,
        use_nao_rsg=args.nao_rsg, params_path=args.params, command=args.command, beam=args.beam,
        walk_mode="target" if args.target is not None else None, recv_timeout_s=args.recv_timeout,
        servo_gain=args.servo_gain, servo_predict=args.servo_predict,
        get_up=not args.no_get_up, heading_hold=not args.no_heading_hold and args.target is None,
        stand_after_beam_s=CLI_STAND_AFTER_BEAM_S,
    )


def run_single(args: argparse.Namespace) -> int:
    """Run one agent until done; map failures to exit codes with one clear message."""
    config = agent_config(args)

    def on_term(_signum: int, _frame: object) -> None:
        raise _Terminated()

    signal.signal(signal.SIGTERM, on_term)
    agent: NaoAgent | None = None
    try:
        agent = NaoAgent(config)
        agent.connect()
        agent.handshake()
        agent.run(max_cycles=args.cycles, on_cycle=_target_walker(agent, args.target) if args.target else None)
        st = agent.stats
        log.info("done after %d cycles (agent compute %.3f ms/cycle mean, %.3f ms max; %d odd perceptions, "
                 "%d skipped as stale)", st.cycles, st.compute_ms_mean, 1000 * st.compute_s_max,
                 st.bad_perceptions, st.skipped_perceptions)
        return EXIT_OK
    except (KeyboardInterrupt, _Terminated):
        log.info("stopped after %d cycles", agent.stats.cycles if agent else 0)
        return EXIT_OK
    except AgentConnectionError as exc:
        log.error("%s", exc)
        return EXIT_CONNECT
    except ServerDisconnected as exc:
        log.error("%s; agent stops", exc)
        return EXIT_DISCONNECT
    except HandshakeError as exc:
        log.error("%s", exc)
        return EXIT_HANDSHAKE
    except (OSError, ValueError) as exc:  # e.g. an unreadable --params file
        log.error("%s", exc)
        return EXIT_ERROR
    finally:
        if agent is not None:
            agent.close()


#: Options whose value may start with a minus sign ("--beam -3,0,0"), which argparse would take for an option.
_SIGNED_VALUE_OPTIONS = ("--beam", "--command", "--target")


def join_signed_values(argv: Sequence[str], options: Sequence[str] = _SIGNED_VALUE_OPTIONS) -> list[str]:
    """Rewrite ``--beam -3,0,0`` as ``--beam=-3,0,0`` so negative coordinates need no ``=``."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if arg in options and len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
            out.append(f"{arg}={nxt}")
            i += 2
        else:
            out.append(arg)
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(join_signed_values(sys.argv[1:] if argv is None else argv))
    if args.count < 1:
        build_parser().error(f"--count must be >= 1, got {args.count}")
    if args.target is not None and args.command != (0.0, 0.0, 0.0):
        build_parser().error("--target walks on its own; leave out --command")
    if args.nao_rsg and args.robot_type != 0:
        build_parser().error("--nao-rsg is robot type 0; use --type without --nao-rsg for other types")
    unum_label = args.unum if args.unum is not None else 0
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format=f"%(asctime)s agent[{args.team}:{unum_label}] %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    if args.control is not None:
        from agent_client.worker import run_worker

        config = AgentConfig(host=args.host, port=args.port, team=args.team, unum=args.unum or 0,
                             robot_type=args.robot_type, params_path=args.params, beam=args.beam,
                             recv_timeout_s=args.recv_timeout, servo_gain=args.servo_gain,
                             servo_predict=args.servo_predict)
        return run_worker(config, args.control, monitor_port=args.monitor_port, reset_mode=args.reset_mode,
                          connect_now=args.connect_now)
    if args.count > 1:
        from agent_client.launcher import launch

        first = args.unum if args.unum else 1
        return launch([_child_args(args, first + i, i) for i in range(args.count)])
    return run_single(args)


if __name__ == "__main__":
    sys.exit(main())
