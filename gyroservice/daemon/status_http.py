"""The status page: a small read-only HTTP server on the daemon's event loop (``[status.http]``).

Routes (GET and HEAD only; anything else is 405, an unknown path 404):

* ``/``: the page (``gyroservice/data/status_page/index.html`` with its ``status.js`` and
  ``status.css`` written into it, and the current status and history in a data block: one
  request draws it); package data, no CDN: the page works where the unit has no internet;
  ``/status.js`` and ``/status.css`` are served alone too;
* ``/status.json``: the status socket's object (:func:`gyroservice.daemon.status.status_dict`,
  encoded by :func:`~gyroservice.daemon.status.status_json`), refreshed once a second;
* ``/history.json``: the last hour at 1 Hz (:class:`History`, columns of equal length);
  ``?since=SEQ`` gives only the samples after sequence number SEQ;
* ``/live.json?since=SEQ``: both in one object, ``{"status": ..., "history": ...}`` (what
  the page polls: one request a second per client).

Cost: one snapshot and at most one JSON encode per second whatever the number of clients
(:class:`JsonCache`); the history is a ring of :data:`HISTORY_LEN` rows, so memory does not
grow with the run time; at most :data:`MAX_CLIENTS` connections, each closed after
:data:`IDLE_TIMEOUT_S` without a request.

HTTP library: ``h11`` (pure Python, no dependencies, a few hundred kB) parses and frames
HTTP/1.1 on asyncio streams. ``aiohttp`` would be a full server, but it brings half a dozen
compiled dependencies into a daemon that serves three small files and two JSON objects;
the standard library's ``http.server`` is thread-per-request and not for asyncio. A
hand-written parser is the part most easily got wrong (framing, keep-alive, request size
limits), which is what h11 does and is tested for.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import errno
import hashlib
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs

import h11

from ..errors import AlreadyRunning, ConfigError
from ..jsonsafe import dumps
from ..resources import data_path
from .status import status_json

log = logging.getLogger("gyroservice.daemon.status_http")

#: the history's length: one hour at :data:`SAMPLE_PERIOD_S`
HISTORY_LEN = 3600
#: s between two snapshots (the history's period and the JSON cache's lifetime)
SAMPLE_PERIOD_S = 1.0
#: connections served at once; more are closed at accept
MAX_CLIENTS = 32
#: s a connection may stay without a complete request (or a write may take)
IDLE_TIMEOUT_S = 30.0
#: bytes of request head accepted (h11 answers 431 / closes beyond)
MAX_REQUEST_BYTES = 8192

#: what the history keeps of each snapshot: its column names and the status keys they come from
HISTORY_KEYS = (
    "heading_deg",
    "heading_sigma_deg",
    "roll_deg",
    "pitch_deg",
    "base_motion",
    "state",
    "ths_mode",
)

_PAGE_PATHS = ("/", "/index.html")
_HTML = "text/html; charset=utf-8"
#: the page's (empty) data block: the server writes the first status and history into it
_INITIAL = b'<script type="application/json" id="initial"></script>'
_PAGE_FILES = {
    "/status.js": ("status.js", "text/javascript; charset=utf-8"),
    "/status.css": ("status.css", "text/css; charset=utf-8"),
}
_JSON = "application/json"
# the page's own files only: no inline script, no other origin (the unit may sit on a
# ship's LAN: nothing it serves should pull from or post to anywhere else)
_CSP = (
    "default-src 'none'; script-src {script}; style-src {style}; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)


class PortInUse(AlreadyRunning):
    """``[status.http] listen``: another program listens on that address (exit 75: it may
    free it; a second gyroservice with the same config is refused earlier, at its
    status socket's lock)."""


@dataclass(frozen=True)
class HistoryRows:
    """Columns of the samples after ``since``: ``t_s`` (Unix time, s), then :data:`HISTORY_KEYS`."""

    seq: int  # the last sample's sequence number (0: none yet)
    columns: dict[str, list[Any]]


class History:
    """The last ``maxlen`` snapshots' :data:`HISTORY_KEYS` (a ring: the oldest goes when full).
    Sample ``n`` (1, 2, ...) has sequence number ``n``."""

    def __init__(self, maxlen: int = HISTORY_LEN) -> None:
        self._rows: deque[tuple[Any, ...]] = deque(maxlen=maxlen)
        self.seq = 0

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def maxlen(self) -> int:
        """The most samples kept."""
        return self._rows.maxlen or 0

    def add(self, t_s: float, snap: dict[str, Any]) -> None:
        """Keep ``snap``'s history keys at Unix time ``t_s`` (s); angles rounded to 1e-4 deg."""
        self.seq += 1
        row = tuple(_round(snap.get(k)) for k in HISTORY_KEYS)
        self._rows.append((self.seq, round(t_s, 3), *row))

    def since(self, seq: int = 0) -> HistoryRows:
        """The samples with a sequence number above ``seq`` (all of them for 0)."""
        n = max(0, min(len(self._rows), self.seq - seq))
        rows = list(self._rows)[len(self._rows) - n :] if n else []
        names = ("seq", "t_s", *HISTORY_KEYS)
        cols = {name: [r[i] for r in rows] for i, name in enumerate(names) if name != "seq"}
        return HistoryRows(self.seq, cols)


def _round(v: Any) -> Any:
    return round(v, 4) if isinstance(v, float) else v


class JsonCache:
    """One encoded body per key until ``invalidate()``: N clients asking for the same
    thing between two snapshots cost one encode."""

    def __init__(self) -> None:
        self._bodies: dict[str, bytes] = {}
        self.encodes = 0  # how many bodies were built (the benchmark and the tests read it)

    def get(self, key: str, build: Callable[[], str | bytes]) -> bytes:
        body = self._bodies.get(key)
        if body is None:
            built = build()
            body = built.encode("utf-8") if isinstance(built, str) else built
            self.encodes += 1
            if len(self._bodies) >= 64:  # distinct ?since= values of odd clients: bounded
                self._bodies.clear()
            self._bodies[key] = body
        return body

    def invalidate(self) -> None:
        self._bodies.clear()


class StatusHttp:
    """The page's data (a snapshot every :data:`SAMPLE_PERIOD_S`, the history) and the
    request handler; :func:`start_status_http` binds it to an address.

    ``snapshot()``: the status object (the daemon's ``status_dict``); ``on_error(exc)``: called
    with an exception ``snapshot`` raised (a bug, for the daemon's supervisor)."""

    def __init__(
        self,
        snapshot: Callable[[], dict[str, Any]],
        on_error: Callable[[BaseException], None] | None = None,
        *,
        history_len: int = HISTORY_LEN,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._snapshot, self._on_error, self._clock = snapshot, on_error, clock
        self.history = History(history_len)
        self.cache = JsonCache()
        self.clients = 0
        self._writers: set[asyncio.StreamWriter] = set()  # the open connections, closed by close()
        self._snap: dict[str, Any] | None = None
        self._files = {path: (_read_page(name), ctype) for path, (name, ctype) in _PAGE_FILES.items()}
        page, self._csp = _inline_page()
        self._page_head, _, self._page_tail = page.partition(_INITIAL)

    # ------------------------------------------------------------ data
    def sample(self) -> None:
        """Take a snapshot now: the next ``/status.json`` serves it; the history keeps it."""
        snap = self._snapshot()
        self._snap = snap
        self.history.add(self._clock(), snap)
        self.cache.invalidate()

    async def sampler(self) -> None:
        """:meth:`sample` every :data:`SAMPLE_PERIOD_S` until cancelled; a snapshot that
        raises is handed to ``on_error`` (and ends the sampling)."""
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while True:
            try:
                self.sample()
            except Exception as exc:
                if self._on_error is None:
                    raise
                self._on_error(exc)
                return
            next_s += SAMPLE_PERIOD_S
            now = loop.time()
            if next_s < now:  # a blocked loop: no burst of catch-up samples
                next_s = now + SAMPLE_PERIOD_S
            await asyncio.sleep(next_s - now)

    def status_body(self) -> bytes:
        if self._snap is None:
            self.sample()
        snap = self._snap
        assert snap is not None
        return self.cache.get("status", lambda: status_json(snap))

    def page_body(self) -> bytes:
        """The page with the current status and the whole history in its data block (one
        request draws it; ``</`` escaped so no value can close the block)."""

        def build() -> bytes:
            data = self.live_body(0).replace(b"</", b"<\\/")
            block = _INITIAL.replace(b"></script>", b">" + data + b"</script>")
            return self._page_head + block + self._page_tail

        try:
            return self.cache.get("page", build)
        except Exception as exc:  # a snapshot that raises: the daemon's bug; the bare page polls
            if self._on_error is None:
                raise
            self._on_error(exc)
            return self._page_head + _INITIAL + self._page_tail

    def live_body(self, since: int) -> bytes:
        """``{"status": ..., "history": ...}``: what the page polls (one request a second)."""

        def build() -> bytes:
            return b'{"status": ' + self.status_body() + b', "history": ' + self.history_body(since) + b"}"

        return self.cache.get(f"live:{since}", build)

    def history_body(self, since: int) -> bytes:
        def build() -> str:
            h = self.history.since(since)
            return dumps(
                {"seq": h.seq, "period_s": SAMPLE_PERIOD_S, "max_len": self.history_max_len, **h.columns},
                nonfinite="null",
            )

        return self.cache.get(f"history:{since}", build)

    @property
    def history_max_len(self) -> int:
        return self.history.maxlen

    # ------------------------------------------------------------ HTTP
    def route(self, method: str, target: str) -> tuple[int, list[tuple[str, str]], bytes]:
        """(status code, headers, body) for a request; HEAD gets GET's headers, no body."""
        if method not in ("GET", "HEAD"):
            return _plain(405, "read-only: only GET and HEAD\n", [("Allow", "GET, HEAD")])
        # the origin form only (a path, a query); nothing a client sends may raise here: an
        # exception in a request is the daemon's fault (on_error), never the client's
        path, _, query = target.partition("?")
        if path == "/status.json":
            body, ctype = self.status_body(), _JSON
        elif path in ("/history.json", "/live.json"):
            since = _since(query)
            if since is None:
                return _plain(400, "since: a sample sequence number (0, 1, 2 ...)\n")
            body = self.history_body(since) if path == "/history.json" else self.live_body(since)
            ctype = _JSON
        elif path in _PAGE_PATHS:
            body, ctype = self.page_body(), _HTML
        elif path in self._files:
            body, ctype = self._files[path]
        else:
            return _plain(404, f"not found: {path}\n")
        headers = [
            ("Content-Type", ctype),
            ("Cache-Control", "no-store" if ctype == _JSON else "no-cache"),
            *_COMMON_HEADERS,
            ("Content-Security-Policy", self._csp),
        ]
        return 200, headers, body

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """One connection: requests in turn (keep-alive) until the client closes, a request
        is malformed, or it idles :data:`IDLE_TIMEOUT_S`."""
        if self.clients >= MAX_CLIENTS:
            writer.close()
            return
        self.clients += 1
        self._writers.add(writer)
        conn = h11.Connection(h11.SERVER, max_incomplete_event_size=MAX_REQUEST_BYTES)
        try:
            await self._serve(conn, reader, writer)
        except (OSError, TimeoutError) as exc:  # a client that goes away or stalls
            log.debug("status page client: %s", exc)
        except h11.RemoteProtocolError as exc:
            if conn.our_state in (h11.IDLE, h11.SEND_RESPONSE):
                with contextlib.suppress(OSError, TimeoutError, h11.LocalProtocolError):
                    await self._send(conn, writer, *_plain(exc.error_status_hint, "bad request\n"), "GET")
        finally:
            self.clients -= 1
            self._writers.discard(writer)
            with contextlib.suppress(OSError):
                writer.close()

    def close_connections(self) -> None:
        """Close every open connection (the daemon stops: no keep-alive outlives it)."""
        for w in list(self._writers):
            with contextlib.suppress(OSError):
                w.close()

    async def _serve(self, conn: h11.Connection, reader: asyncio.StreamReader, writer: Any) -> None:
        while True:
            event = conn.next_event()
            if event is h11.NEED_DATA:
                data = await asyncio.wait_for(reader.read(65536), IDLE_TIMEOUT_S)
                conn.receive_data(data)
            elif isinstance(event, h11.Request):
                method, target = (
                    event.method.decode("ascii", "replace"),
                    event.target.decode("ascii", "replace"),
                )
                try:
                    code, headers, body = self.route(method, target)
                except Exception as exc:  # a snapshot that raises: the daemon's bug, not the client's
                    if self._on_error is None:
                        raise
                    self._on_error(exc)
                    code, headers, body = _plain(500, "internal error\n")
                if method not in ("GET", "HEAD") or _has_body(event):
                    headers.append(("Connection", "close"))  # no body is read: the connection ends
                await self._send(conn, writer, code, headers, body, method)
                if conn.our_state is h11.MUST_CLOSE:
                    return
            elif isinstance(event, h11.EndOfMessage):
                if conn.our_state is h11.DONE and conn.their_state is h11.DONE:
                    conn.start_next_cycle()
            elif isinstance(event, h11.ConnectionClosed) or event is h11.PAUSED:
                return
            # h11.Data: a request body, read and dropped

    async def _send(
        self,
        conn: h11.Connection,
        writer: Any,
        code: int,
        headers: list[tuple[str, str]],
        body: bytes,
        method: str,
    ) -> None:
        headers = [*headers, ("Content-Length", str(len(body)))]
        out = conn.send(h11.Response(status_code=code, headers=headers)) or b""
        if method != "HEAD":
            out += conn.send(h11.Data(data=body)) or b""
        out += conn.send(h11.EndOfMessage()) or b""
        writer.write(out)
        await asyncio.wait_for(writer.drain(), IDLE_TIMEOUT_S)


_COMMON_HEADERS = (
    ("X-Content-Type-Options", "nosniff"),
    ("Referrer-Policy", "no-referrer"),
)


def _plain(
    code: int, text: str, extra: list[tuple[str, str]] | None = None
) -> tuple[int, list[tuple[str, str]], bytes]:
    headers = [
        ("Content-Type", "text/plain; charset=utf-8"),
        *(extra or []),
        *_COMMON_HEADERS,
        ("Content-Security-Policy", _CSP.format(script="'none'", style="'none'")),
    ]
    return code, headers, text.encode("utf-8")


def _since(query: str) -> int | None:
    """``since=N`` of a query string (0 when absent), None when N is not a sequence number."""
    try:
        values = parse_qs(query, errors="replace").get("since", ["0"])
    except ValueError:  # pragma: no cover - parse_qs with errors="replace" does not raise
        return None
    v = values[-1]
    return int(v) if v.isascii() and v.isdigit() and len(v) <= 18 else None


def _has_body(req: h11.Request) -> bool:
    for name, value in req.headers:
        if name == b"transfer-encoding" or (name == b"content-length" and value.strip() != b"0"):
            return True
    return False


def _read_page(name: str) -> bytes:
    return data_path("status_page", name).read_bytes()


def _inline_page() -> tuple[bytes, str]:
    """index.html with status.css and status.js written into it (one request for the page:
    on a loaded 2-core machine each further round trip costs ~0.1-0.3 s of the load), and
    the Content-Security-Policy that allows exactly those two blocks (by their sha256)."""
    html = _read_page("index.html").decode("utf-8")
    css = _read_page("status.css").decode("utf-8")
    js = _read_page("status.js").decode("utf-8")
    link, script = '<link rel="stylesheet" href="status.css">', '<script src="status.js"></script>'
    if link not in html or script not in html or _INITIAL.decode() not in html:  # pragma: no cover
        raise RuntimeError(
            "status_page/index.html: the stylesheet link, a script tag or the data block is missing"
        )
    html = html.replace(link, f"<style>{css}</style>").replace(script, f"<script>{js}</script>")

    def sha(text: str) -> str:
        return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode() + "'"

    return html.encode("utf-8"), _CSP.format(script=sha(js), style=sha(css))


class StatusHttpServer:
    """The listening server and its sampler; ``close()`` stops both."""

    def __init__(self, server: asyncio.Server, app: StatusHttp, sampler: asyncio.Task[None]) -> None:
        self.server, self.app, self._sampler = server, app, sampler

    @property
    def port(self) -> int:
        """The port bound (the configured one, or the kernel's choice for 0)."""
        return int(self.server.sockets[0].getsockname()[1])

    def close(self) -> None:
        self._sampler.cancel()
        self.server.close()
        self.app.close_connections()


async def start_status_http(
    host: str,
    port: int,
    snapshot: Callable[[], dict[str, Any]],
    on_error: Callable[[BaseException], None] | None = None,
    **kwargs: Any,
) -> StatusHttpServer:
    """Serve the status page on ``host:port`` (``kwargs`` go to :class:`StatusHttp`).
    Raises PortInUse (75) when another program listens there, ConfigError (78) naming
    ``status.http.listen`` when the address cannot be bound (not this host's, a port below
    1024 without the capability)."""
    app = StatusHttp(snapshot, on_error, **kwargs)
    where = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    try:
        server = await asyncio.start_server(app.handle, host, port, reuse_address=True)
    except OSError as exc:
        why = exc.strerror or str(exc)
        if exc.errno == errno.EADDRINUSE:
            raise PortInUse(
                f"status.http.listen = {where!r}: the address is in use by another program "
                f"({why}); stop it or choose another port"
            ) from None
        if exc.errno == errno.EAFNOSUPPORT:  # the shipped unit's sandbox: no IP socket at all
            why += (
                " (under the shipped systemd unit, RestrictAddressFamilies= allows no IP: "
                "the status page needs a drop-in, docs/guide/status-page.md)"
            )
        raise ConfigError(
            f"status.http.listen = {where!r}: cannot listen there: {why}",
            [("status.http.listen", why)],
        ) from None
    sampler = asyncio.create_task(app.sampler(), name="status-http-sampler")
    srv = StatusHttpServer(server, app, sampler)
    log.info(
        "status page on http://%s/", f"{where.rsplit(':', 1)[0]}:{srv.port}", extra={"event": "status_http"}
    )
    return srv


__all__ = ["HISTORY_LEN", "History", "PortInUse", "StatusHttp", "StatusHttpServer", "start_status_http"]
