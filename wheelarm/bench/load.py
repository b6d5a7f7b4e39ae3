"""A loaded computer around a trial: phones polling the status, phones watching, busy cores."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from types import TracebackType

from wheelarm.bench.stream_client import StreamClient

POLL_PERIOD_S = 0.1  # a poller asks for the status this often (a phone's GUI does every 0.25 s)
# One process spinning on a core: a software update, thermal throttling, another program.
HOG_CODE = "while True: pass"


class StatusPoller:
    """A client asking for ``/api/status`` over and over, in a thread of its own."""

    def __init__(self, base_url: str, token: str) -> None:
        self.request = urllib.request.Request(
            f"{base_url}/api/status", headers={"Authorization": f"Bearer {token}"}
        )
        self.answered = 0
        self.refused = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="status poller", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(POLL_PERIOD_S):
            try:
                with urllib.request.urlopen(self.request, timeout=10) as answer:
                    answer.read()
                self.answered += 1
            except urllib.error.HTTPError:
                self.refused += 1  # throttled: the app defends itself, the poller goes on
            except OSError:
                self._stop.wait(0.5)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=15)


class Load:
    """``pollers`` status pollers, ``streams`` video watchers and a spinning process per core,
    all stopped on the way out."""

    def __init__(self, base_url: str, token: str, pollers: int, streams: int, hogs: int) -> None:
        self.base_url, self.token = base_url, token
        self.pollers_n, self.streams_n, self.hogs_n = pollers, streams, hogs
        self.pollers: list[StatusPoller] = []
        self.streams: list[StreamClient] = []
        self.hogs: list[subprocess.Popen[bytes]] = []

    @classmethod
    def heavy(cls, base_url: str, token: str) -> Load:
        """50 pollers, 10 streams, one spinning process per core."""
        return cls(base_url, token, 50, 10, os.cpu_count() or 1)

    def __enter__(self) -> Load:
        self.hogs = [subprocess.Popen([sys.executable, "-c", HOG_CODE]) for _ in range(self.hogs_n)]
        self.streams = [StreamClient(self.base_url, self.token) for _ in range(self.streams_n)]
        self.pollers = [StatusPoller(self.base_url, self.token) for _ in range(self.pollers_n)]
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        for hog in self.hogs:
            hog.kill()
            hog.wait()
        for poller in self.pollers:
            poller.close()
        for stream in self.streams:
            stream.close()

    def summary(self) -> dict[str, int]:
        """What the load got from the app: status answers, refusals, video bytes (KiB)."""
        return {
            "status_answered": sum(p.answered for p in self.pollers),
            "status_refused": sum(p.refused for p in self.pollers),
            "stream_kb": round(sum(s.bytes_read for s in self.streams) / 1024),
        }
