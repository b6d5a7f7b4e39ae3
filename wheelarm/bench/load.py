"""A loaded computer around a trial: phones polling the status, phones watching, busy cores."""

from __future__ import annotations

import http.client
import os
import subprocess
import sys
import threading
import urllib.parse

POLL_PERIOD_S = 0.1  # a poller asks for the status this often (a phone's GUI does every 0.25 s)
# One process spinning on a core: a software update, thermal throttling, another program.
HOG_CODE = "while True: pass"


def client_address(index: int) -> str:
    """A loopback address of its own for client ``index`` (Linux answers all of 127/8), so
    that the app sees many phones, as it would on a Wi-Fi, not one client that floods it."""
    return f"127.0.{1 + index // 250}.{1 + index % 250}"


class LoadClient:
    """A client of its own address reading ``path`` over and over, in a thread of its own:
    the status every ``POLL_PERIOD_S``, or a video stream as fast as it comes."""

    def __init__(self, base_url: str, token: str, path: str, index: int) -> None:
        url = urllib.parse.urlsplit(base_url)
        self.host, self.port = url.hostname or "127.0.0.1", url.port or 80
        self.path, self.token = path, token
        self.source = (client_address(index), 0)
        self.answered = 0
        self.refused = 0
        self.bytes_read = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"load {path}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        streaming = self.path.endswith(".mjpg")
        while not self._stop.is_set():
            conn = http.client.HTTPConnection(
                self.host, self.port, timeout=10, source_address=self.source
            )
            try:
                conn.request("GET", self.path, headers={"Authorization": f"Bearer {self.token}"})
                answer = conn.getresponse()
                if answer.status >= 400:
                    self.refused += 1  # throttled: the app defends itself, the client goes on
                if not streaming:
                    self.bytes_read += len(answer.read())
                while streaming and not self._stop.is_set() and (chunk := answer.read(65536)):
                    self.bytes_read += len(chunk)
                self.answered += answer.status < 400
            except OSError:
                self._stop.wait(0.5)  # the app busy or refusing: ask again, as a phone does
            finally:
                conn.close()
            self._stop.wait(POLL_PERIOD_S)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=15)


class Load:
    """``pollers`` status pollers, ``streams`` video watchers and a spinning process per core,
    all stopped on the way out."""

    def __init__(self, base_url: str, token: str, pollers: int, streams: int, hogs: int) -> None:
        self.base_url, self.token = base_url, token
        self.pollers_n, self.streams_n, self.hogs_n = pollers, streams, hogs
        self.pollers: list[LoadClient] = []
        self.streams: list[LoadClient] = []
        self.hogs: list[subprocess.Popen[bytes]] = []

    @classmethod
    def heavy(cls, base_url: str, token: str) -> Load:
        """50 pollers, 10 streams, one spinning process per core."""
        return cls(base_url, token, 50, 10, os.cpu_count() or 1)

    def __enter__(self) -> Load:
        self.hogs = [subprocess.Popen([sys.executable, "-c", HOG_CODE]) for _ in range(self.hogs_n)]
        # The bench's own client is 127.0.0.1: the load's clients start after it.
        self.streams = [
            LoadClient(self.base_url, self.token, "/stream.mjpg", 1 + i)
            for i in range(self.streams_n)
        ]
        self.pollers = [
            LoadClient(self.base_url, self.token, "/api/status", 1 + self.streams_n + i)
            for i in range(self.pollers_n)
        ]
        return self

    def __exit__(self, *_exc: object) -> None:
        for hog in self.hogs:
            hog.kill()
            hog.wait()
        for client in (*self.pollers, *self.streams):
            client.close()

    def summary(self) -> dict[str, int]:
        """What the load got from the app: status answers, refusals, video bytes (KiB)."""
        return {
            "status_answered": sum(p.answered for p in self.pollers),
            "status_refused": sum(p.refused for p in self.pollers),
            "stream_kb": round(sum(s.bytes_read for s in self.streams) / 1024),
        }
