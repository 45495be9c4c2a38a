"""The status page's server on a fake snapshot source, for its unit and browser tests:
:class:`ServerThread` runs :func:`gyroservice.daemon.status_http.start_status_http` on an
event loop of its own thread; :func:`get` asks it through the standard library's
``http.client`` (an HTTP implementation independent of the server's)."""

from __future__ import annotations

import asyncio
import http.client
import threading
from collections.abc import Callable
from typing import Any

from gyroservice.daemon.status_http import start_status_http


class FakeSource:
    """A status snapshot that changes on every call (so a cached body is visible as one)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self) -> dict[str, Any]:
        self.calls += 1
        return {
            "state": "ALIGNED",
            "heading_deg": 10.0 + self.calls,
            "heading_sigma_deg": 0.1,
            "roll_deg": 1.5,
            "pitch_deg": -0.5,
            "base_motion": "still",
            "ths_mode": "A",
            "calls": self.calls,
        }


class ServerThread:
    """``start_status_http`` on 127.0.0.1 (a free port) in an event loop of its own thread."""

    def __init__(self, snapshot: Callable[[], dict[str, Any]], **kwargs: Any) -> None:
        self.loop = asyncio.new_event_loop()
        self.started = threading.Event()
        self.errors: list[BaseException] = []
        self._args = (snapshot, kwargs)
        self.t = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.t.start()
        fut = asyncio.run_coroutine_threadsafe(self._start(), self.loop)
        self.srv = fut.result(10)
        self.port = self.srv.port

    async def _start(self) -> Any:
        snapshot, kwargs = self._args
        return await start_status_http("127.0.0.1", 0, snapshot, self.errors.append, **kwargs)

    def call(self, fn: Callable[[], Any]) -> Any:
        """``fn()`` on the server's loop (its state is the loop's)."""

        async def run() -> Any:
            return fn()

        return asyncio.run_coroutine_threadsafe(run(), self.loop).result(10)

    def close(self) -> None:
        self.call(self.srv.close)

        async def settle() -> None:  # the connections' handlers end (closed above) before the loop
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        asyncio.run_coroutine_threadsafe(settle(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.t.join(5)
        self.loop.close()


def get(port: int, path: str, method: str = "GET", body: bytes | None = None) -> http.client.HTTPResponse:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    c.request(method, path, body=body)
    r = c.getresponse()
    r.body = r.read()  # type: ignore[attr-defined]
    c.close()
    return r
