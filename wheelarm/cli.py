"""The ``wheelarm`` command: run, drivers, bench, calibrate, doctor."""

from __future__ import annotations

import argparse
import asyncio
import errno
import gc
import json
import logging
import math
import os
import signal
import socket
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from wheelarm.config import Config, load_config
from wheelarm.errors import ConfigError, WheelarmError
from wheelarm.memory import settle_allocator

if TYPE_CHECKING:
    from wheelarm.calibration import Board

DEFAULT_CONFIG = "config.yaml"
SHUTDOWN_GRACE_S = 1.5
RELEASE_LIMIT_S = 0.8  # the back-off of a touching finger at shutdown, at most (wall time)
MAX_PORT = 65535
MAX_BOARD_LENGTH_M = 1.0  # a calibration board's square or marker: centimetres, never metres


class OneLineParser(argparse.ArgumentParser):
    """A command-line mistake is one line on stderr and exit status 2, not a usage screen."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see --help)\n")


def _common(top_level: bool) -> OneLineParser:
    """``--config``, ``--set`` and ``-v``, accepted before and after the subcommand.

    argparse copies every subcommand default over the top-level value, so the subcommand's
    copies default to SUPPRESS and keep their ``--set`` items apart: ``parse_args`` combines
    both positions (the subcommand's ``--config`` wins; ``--set`` items accumulate, top first).
    """
    common = OneLineParser(add_help=False)
    common.add_argument(
        "--config",
        default=DEFAULT_CONFIG if top_level else argparse.SUPPRESS,
        metavar="PATH",
        help=f"config file (default: {DEFAULT_CONFIG})",
    )
    common.add_argument(
        "--set",
        dest="overrides" if top_level else "sub_overrides",
        action="append",
        default=[] if top_level else argparse.SUPPRESS,
        metavar="dotted.path=VALUE",
        help="override a config key (VALUE is YAML); repeatable",
    )
    common.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=False if top_level else argparse.SUPPRESS,
        help="debug logging",
    )
    return common


def build_parser() -> argparse.ArgumentParser:
    common = _common(top_level=False)
    parser = OneLineParser(
        prog="wheelarm",
        description="One-touch button pressing for a wheelchair-mounted robot arm.",
        parents=[_common(top_level=True)],
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", parents=[common], help="start the arm and the phone GUI")
    run.add_argument("--host", default=None, help="listen address (default: web.host)")
    run.add_argument("--port", type=_port, default=None, help="TCP port, 0 = any free (web.port)")

    sub.add_parser("drivers", parents=[common], help="list installed drivers and whether they load")

    bench = sub.add_parser("bench", parents=[common], help="benchmarks (simulator, lockstep)")
    bench.add_argument("which", choices=["accuracy", "pipeline", "task", "control", "soak", "jog"])
    bench.add_argument("--json", action="store_true", help="last line of output is one JSON object")
    bench.add_argument(
        "--trials",
        type=_positive_int,
        default=None,
        help="trials / samples (task, accuracy, jog); timing rounds (pipeline, default 3)",
    )
    bench.add_argument("--plot", default=None, metavar="PATH", help="accuracy: write a PNG")
    bench.add_argument(
        "--no-finger-calibration",
        action="store_true",
        help="task: skip the per-trial finger calibration (the raw build errors)",
    )
    bench.add_argument(
        "--realtime",
        action="store_true",
        help="task, soak: on the wall clock, `wheelarm run` touched over its web API, the "
        "simulated world in a process of its own (soak: a stream client watching)",
    )
    bench.add_argument(
        "--presses",
        type=_positive_int,
        default=None,
        help="soak: presses in one app instance (default 200; 30 with --realtime)",
    )
    bench.add_argument(
        "--cpu-budget",
        type=_fraction,
        default=None,
        metavar="F",
        help="task --realtime, jog: hold the app to this fraction of one core (Linux cgroups, "
        "root)",
    )
    bench.add_argument(
        "--watch",
        action="store_true",
        help="task --realtime: a phone watches the video all along, as a user does",
    )
    bench.add_argument(
        "--load",
        action="store_true",
        help="task --realtime: each press beside 50 status pollers, 10 video watchers and a "
        "spinning process per core",
    )
    bench.add_argument(
        "--world-in-app",
        action="store_true",
        help="task --realtime: the app runs the simulated world itself, as a plain "
        "`wheelarm run` does (the CPU budget then holds both)",
    )

    cal = sub.add_parser(
        "calibrate", parents=[common], help="calibrate the camera, the joints or the finger"
    )
    cal.add_argument("what", choices=["camera", "joints", "finger"])
    cal.add_argument("--views", type=_positive_int, default=15, help="camera: views to collect")
    board = cal.add_mutually_exclusive_group()
    board.add_argument(
        "--board",
        type=_grid,
        default=(9, 6),
        metavar="COLSxROWS",
        help="camera: a chessboard, counted by its inner corners (default: 9x6)",
    )
    board.add_argument(
        "--charuco",
        type=_grid,
        default=None,
        metavar="SQUARESXxSQUARESY",
        help="camera: a ChArUco board instead, counted by its squares (e.g. 7x5); needs --marker-m",
    )
    cal.add_argument(
        "--square-m", type=_length_m, default=0.025, help="camera: square side (m, default: 0.025)"
    )
    cal.add_argument(
        "--marker-m", type=_length_m, default=None, help="camera: ChArUco marker side (m)"
    )
    cal.add_argument(
        "--charuco-dict",
        default="DICT_4X4_50",
        metavar="NAME",
        help="camera: the ChArUco board's ArUco dictionary (default: %(default)s)",
    )

    sub.add_parser("doctor", parents=[common], help="check every configured device")
    return parser


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line, with ``--config``/``--set``/``-v`` from both sides of the command."""
    args = build_parser().parse_args(argv)
    args.overrides = [*args.overrides, *vars(args).pop("sub_overrides", [])]
    return args


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be at least 1")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port number") from None
    if not 0 <= value <= MAX_PORT:
        raise argparse.ArgumentTypeError(f"{text}: a port is 0 (any free one) to {MAX_PORT}")
    return value


def _length_m(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0.0 < value <= MAX_BOARD_LENGTH_M):
        raise argparse.ArgumentTypeError(
            f"{text}: a length in metres, in (0, {MAX_BOARD_LENGTH_M}]"
        )
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text}: a fraction of one core, in (0, 1]")
    return value


def _grid(text: str) -> tuple[int, int]:
    """``9x6`` → (9, 6): a board's size on the command line."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two counts like 9x6") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: each count must be at least 2")
    return cols, rows


def _load(args: argparse.Namespace) -> Config:
    return load_config(args.config, args.overrides)


def _listen(host: str, port: int) -> socket.socket:
    """The server's socket, bound before any driver starts: a busy port must touch no device."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # "::" means every address: IPv4 ones too (create_server would make it IPv6-only).
    dualstack = host == "::" and socket.has_dualstack_ipv6()
    try:
        return socket.create_server(
            (host, port), family=family, backlog=128, dualstack_ipv6=dualstack
        )
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise StartupError(
                f"port {port} is in use — is wheelarm already running? Use --port to pick another"
            ) from None
        raise StartupError(f"cannot listen on {host or '*'}:{port}: {exc.strerror}") from None


class StartupError(WheelarmError):
    """``wheelarm run`` cannot start; nothing was opened (exit status 2)."""


async def _serve(config: Config, host: str, port: int) -> int:

    from wheelarm.app import App
    from wheelarm.extensions import load_extensions
    from wheelarm.priority import raise_control_path, worker_pool
    from wheelarm.setup_steps import setup_steps
    from wheelarm.web.connections import ConnectionGuard, GuardedSockSite
    from wheelarm.web.log_guard import guard_logs
    from wheelarm.web.pairing_links import gui_pairing, print_pairing_links
    from wheelarm.web.server import PAIRING_KEY, create_web_app, make_runner

    sock = _listen(host, port)
    # Before any worker thread exists: they inherit this thread's priority and lower their own.
    logging.getLogger(__name__).info("%s", raise_control_path())
    asyncio.get_running_loop().set_default_executor(worker_pool(name="worker"))
    # Handlers first: a signal while the drivers start or the QR code renders must still halt
    # the arm and stop the drivers (the default action would kill the process on the spot).
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    for extension in load_extensions():
        config = await extension.prepare(config)
    app = App(config)
    guard_logs(app.token)
    web_app = create_web_app(app)
    runner = make_runner(web_app, SHUTDOWN_GRACE_S)
    try:
        await runner.setup()  # starts the app: drivers, then stages
    except BaseException:
        sock.close()
        raise
    site = GuardedSockSite(runner, sock, ConnectionGuard())
    await site.start()
    # A token the user chose (environment, config) is not printed where logs may keep it; a
    # random one is, since this is the only place to learn it.
    chosen = bool(os.environ.get("WHEELARM_TOKEN") or config.web.token)
    shown = None if chosen and not sys.stdout.isatty() else app.token
    # Reading the interfaces and drawing the QR Code stay off the loop the control path runs on.
    # The GUI's "Pair another phone" shows the same QR Code (the page asking holds the token),
    # ready by the time the printed one is.
    pairing = await asyncio.to_thread(gui_pairing, host, sock, app.token)
    web_app[PAIRING_KEY].update(pairing or {})
    await asyncio.to_thread(print_pairing_links, host, sock, shown)
    for step in setup_steps(config):
        print(f"wheelarm: {step.text}", flush=True)
    await stop.wait()
    print("wheelarm: stopping (arm halted)", flush=True)
    app.halt("signal received")
    # A halt in the press window leaves the finger on the button; the control loop's relief
    # backs it off, and the stages must still run for that.
    await app.release_touch(RELEASE_LIMIT_S)
    try:
        await asyncio.wait_for(runner.cleanup(), timeout=SHUTDOWN_GRACE_S)
    except TimeoutError:
        logging.getLogger(__name__).warning("shutdown took too long; exiting anyway")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    config = _load(args)
    host = args.host if args.host is not None else config.web.host
    port = args.port if args.port is not None else config.web.port
    try:
        code = asyncio.run(_serve(config, host, port))
    except StartupError as exc:
        print(f"wheelarm: {exc}", file=sys.stderr)
        return 2
    # Arm halted, drivers stopped, no thread left: all that remains is the interpreter's
    # shutdown, whose full garbage-collection passes over the heap made SIGTERM-to-exit take
    # 0.2-0.9 s here and up to 2.3 s on a busy host. Frozen objects are skipped by those passes
    # (the memory goes back with the process); atexit handlers and stream flushing still run.
    gc.freeze()
    return code


def cmd_drivers(args: argparse.Namespace) -> int:
    from wheelarm.drivers import GROUPS, list_drivers

    # The list is most useful when the config names a driver that is not installed, so a
    # config error does not hide it: the drivers are listed, then the errors, then status 2.
    problems: list[str] = []
    try:
        config: Config | None = _load(args)
    except ConfigError as exc:
        config, problems = None, exc.messages
    rows = list_drivers()
    width = max((len(r.name) for r in rows), default=4)
    for kind, group in GROUPS.items():
        print(f"{kind} ({group}):")
        chosen = getattr(config.drivers, kind).driver if config else None
        kind_rows = [r for r in rows if r.kind == kind]
        if not kind_rows:
            print("  (none installed)")
        for row in kind_rows:
            mark = "*" if row.name == chosen else " "
            state = "ok" if row.reason is None else f"unavailable: {row.reason}"
            print(f" {mark}{row.name:<{width}}  {state}")
    if config is None:
        print("(config invalid: no driver marked as chosen)")
        for line in problems:
            print(line, file=sys.stderr)
        return 2
    print("(* = chosen in the config)")
    return 0


def _print_result(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        print(json.dumps(result, indent=2))


def cmd_bench(args: argparse.Namespace) -> int:
    config = _load(args)
    if args.realtime and args.which not in ("task", "soak"):
        raise SystemExit("wheelarm bench: --realtime belongs to `bench task` and `bench soak`")
    if args.cpu_budget is not None and args.which not in ("task", "jog"):
        raise SystemExit(
            "wheelarm bench: --cpu-budget belongs to `bench task --realtime` and `bench jog`"
        )
    if args.presses is not None and args.which != "soak":
        raise SystemExit("wheelarm bench: --presses belongs to `bench soak`")
    if args.cpu_budget is not None and args.which == "task" and not args.realtime:
        raise SystemExit("wheelarm bench: --cpu-budget needs --realtime (lockstep time waits)")
    realtime_task = args.realtime and args.which == "task"
    flags = (("--watch", args.watch), ("--load", args.load), ("--world-in-app", args.world_in_app))
    for flag, given in flags:
        if given and not realtime_task:
            raise SystemExit(f"wheelarm bench: {flag} belongs to `bench task --realtime`")
    if args.which == "control":
        from wheelarm.bench.control import run_control_bench

        result = run_control_bench(config)
    elif args.which == "accuracy":
        from wheelarm.bench.accuracy import run_accuracy_bench

        kwargs: dict[str, Any] = {"plot_path": args.plot}
        if args.trials:
            kwargs["n"] = args.trials
        result = run_accuracy_bench(config, **kwargs)
    elif args.which == "pipeline":
        from wheelarm.bench.pipeline import run_pipeline_bench
        from wheelarm.bench.realtime import app_cpu

        result = run_pipeline_bench(config, rounds=args.trials or 3)
        # The stages alone say little about a given Pi: the whole app's CPU on the wall clock.
        result["app"] = app_cpu(config, args.config, args.overrides)
    elif args.which == "jog":
        from wheelarm.bench.jog import run_jog_bench

        result = run_jog_bench(
            config, args.config, args.overrides, args.trials or 20, args.cpu_budget
        )
    elif args.which == "soak":
        from wheelarm.bench.soak import run_soak_bench

        presses = args.presses or (30 if args.realtime else 200)
        result = run_soak_bench(config, args.config, args.overrides, presses, args.realtime)
    elif args.realtime:
        from wheelarm.bench.realtime import run_realtime_bench

        result = run_realtime_bench(
            config,
            args.config,
            args.overrides,
            trials=args.trials or 20,
            cpu_budget=args.cpu_budget,
            calibrate_finger=not args.no_finger_calibration,
            watch=args.watch,
            loaded=args.load,
            world_in_app=args.world_in_app,
        )
    else:
        from wheelarm.bench.task import run_task_bench

        result = run_task_bench(
            config, trials=args.trials or 50, calibrate_finger=not args.no_finger_calibration
        )
    _print_result(result, args.json)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    config = _load(args)
    from wheelarm import calibration

    if args.what == "camera":
        return asyncio.run(
            calibration.calibrate_camera_command(
                config, Path(args.config), views=args.views, board=_camera_board(args)
            )
        )
    if args.what == "finger":
        from wheelarm.finger_calibration import calibrate_finger_command

        return asyncio.run(calibrate_finger_command(config, Path(args.config)))
    return asyncio.run(calibration.calibrate_joints_command(config, Path(args.config)))


def _camera_board(args: argparse.Namespace) -> Board:
    from wheelarm.calibration import CharucoSpec, Chessboard

    if args.charuco is None:
        if args.marker_m is not None:
            raise ConfigError(["--marker-m belongs to a ChArUco board: give --charuco too"])
        cols, rows = args.board
        return Chessboard(cols, rows, args.square_m)
    if args.marker_m is None:
        raise ConfigError(["--charuco needs --marker-m, the side of its markers (m)"])
    squares_x, squares_y = args.charuco
    return CharucoSpec(squares_x, squares_y, args.square_m, args.marker_m, args.charuco_dict)


def cmd_doctor(args: argparse.Namespace) -> int:
    config = _load(args)
    from wheelarm import doctor

    results = asyncio.run(doctor.run_doctor(config))
    print(doctor.format_table(results))
    return 0 if all(r.ok for r in results) else 1


COMMANDS = {
    "run": cmd_run,
    "drivers": cmd_drivers,
    "bench": cmd_bench,
    "calibrate": cmd_calibrate,
    "doctor": cmd_doctor,
}


def main(argv: Sequence[str] | None = None) -> int:
    # OpenBLAS's threaded kernels run ~100x slower when the other core is busy (the mapper and
    # the tracker share two cores); numpy is not imported yet, so this still takes effect.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    settle_allocator()  # before any thread: a day of presses must not grow the heap
    args = parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return COMMANDS[args.command](args)
    except ConfigError as exc:
        for line in exc.messages:
            print(line, file=sys.stderr)
        return 2
    except WheelarmError as exc:
        print(f"wheelarm: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
