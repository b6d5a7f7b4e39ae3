"""A phone watching the app's video: what a benchmark adds to be a GUI user's load."""

from __future__ import annotations

import threading
import urllib.request


class StreamClient:
    """A phone watching: reads ``/stream.mjpg`` as fast as it comes, in a thread of its own."""

    def __init__(self, base_url: str, token: str) -> None:
        self.request = urllib.request.Request(
            f"{base_url}/stream.mjpg", headers={"Authorization": f"Bearer {token}"}
        )
        self.bytes_read = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="stream client", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                with urllib.request.urlopen(self.request, timeout=10) as stream:
                    while not self._stop.is_set():
                        chunk = stream.read(65536)
                        if not chunk:
                            break
                        self.bytes_read += len(chunk)
            except OSError:
                self._stop.wait(0.5)  # the app restarting or busy: watch again, as a phone does

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=15)
