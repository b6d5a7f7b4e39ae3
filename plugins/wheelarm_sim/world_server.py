"""The simulated world as a process of its own, so that it costs the app's CPU nothing.

``python -m wheelarm_sim.world_server --address PATH [--config FILE] [--set key=value ...]``
builds the world on the wall clock and serves it on the Unix socket PATH; the app reaches it
with ``--set sim.world=PATH``. Like real hardware it goes on doing what it was last told while
the app is slow, stalled or stopped.
"""

from __future__ import annotations

import argparse
import logging
import os
import pickle
import signal
import sys
import threading
from collections.abc import Sequence
from multiprocessing.connection import Connection, Listener
from pathlib import Path
from typing import Any

from wheelarm.clock import RealClock
from wheelarm.config import load_config
from wheelarm.errors import ConfigError
from wheelarm_sim.extension import WORLD_READY
from wheelarm_sim.frame_share import FrameSlot
from wheelarm_sim.remote_world import FRAME_CALLS, PICKLE_PROTOCOL, SERVED, plain
from wheelarm_sim.world import SimWorld

log = logging.getLogger("wheelarm_sim.world_server")


def serve_connection(world: SimWorld, conn: Connection, slots: set[FrameSlot]) -> None:
    """Answer one client's calls until it hangs up; frames go through its shared slot."""
    slot = FrameSlot()
    slots.add(slot)
    with conn:
        try:
            while True:
                try:
                    name, args = pickle.loads(conn.recv_bytes())
                except (EOFError, OSError):
                    return
                try:
                    if name not in SERVED:
                        raise ValueError(f"the world serves no call named {name!r}")
                    value = getattr(world, name)(*args)
                    if name in FRAME_CALLS:
                        value = slot.describe(value)
                    reply: tuple[bool, Any] = (True, plain(value))
                except Exception as exc:  # the caller gets it; the world goes on
                    reply = (False, (type(exc).__name__, str(exc)))
                try:
                    conn.send_bytes(pickle.dumps(reply, PICKLE_PROTOCOL))
                except (OSError, EOFError):
                    return
        finally:
            slot.close()
            slots.discard(slot)


def serve(world: SimWorld, address: str) -> None:
    """Accept clients on ``address`` (a Unix socket path) until the process is told to stop."""
    path = Path(address)
    path.unlink(missing_ok=True)
    slots: set[FrameSlot] = set()
    try:
        with Listener(address, family="AF_UNIX") as listener:
            os.chmod(address, 0o600)  # only this user's processes may drive the simulated arm
            print(f"{WORLD_READY}{address}", flush=True)
            while True:
                conn = listener.accept()
                threading.Thread(
                    target=serve_connection,
                    args=(world, conn, slots),
                    name="world-client",
                    daemon=True,
                ).start()
    finally:
        # The client threads are daemons that die with the process: their slots go here.
        for slot in list(slots):
            slot.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wheelarm_sim.world_server")
    parser.add_argument("--address", required=True, help="Unix socket path to serve on")
    parser.add_argument("--config", default="config.yaml", help="config file")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="dotted.path=VALUE"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        config = load_config(args.config, args.overrides)
    except ConfigError as exc:
        print(f"world: {exc}", file=sys.stderr)
        return 2
    if config.sim.clock != "realtime":
        print("world: a world process runs on the wall clock (sim.clock=realtime)", file=sys.stderr)
        return 2
    world = SimWorld(config, RealClock())
    world.warm_renderer()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        serve(world, args.address)
    except KeyboardInterrupt:
        pass
    finally:
        Path(args.address).unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
