"""The status page's HTTP server (gyroservice.daemon.status_http): the routes, 404, read-only
(every method but GET/HEAD refused), the JSON encoded once per snapshot whatever the number
of clients, the history ring bounded, the ``[status.http] listen`` key refused when malformed,
a port in use a clear refusal (75, no traceback). Requests go through the standard library's
``http.client`` (an HTTP implementation independent of the server's h11)."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import errno
import hashlib
import http.client
import json
import os
import re
import socket
import time
import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gyroservice.config import load_config
from gyroservice.daemon.refusals import check_reload
from gyroservice.daemon.status import status_json
from gyroservice.daemon.status_http import (
    HISTORY_KEYS,
    HISTORY_LEN,
    History,
    PortInUse,
    StatusHttp,
    start_status_http,
)
from gyroservice.errors import EX_CONFIG, EX_TEMPFAIL, ConfigError, exit_code
from tests.helpers.daemon_proc import DaemonProc, fog_config
from tests.helpers.harness import DaemonThread
from tests.helpers.status_page import FakeSource, ServerThread, get


@pytest.fixture
def server() -> Iterator[tuple[ServerThread, FakeSource]]:
    src = FakeSource()
    s = ServerThread(src)
    try:
        yield s, src
    finally:
        s.close()


# ---------------------------------------------------------------- routes
_APP = StatusHttp(FakeSource(), clock=lambda: 0.0)  # the fuzz test's: built once (reads the page files)


def _sha256_source(text: bytes) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text).digest()).decode() + "'"


def test_page_and_its_files_are_served(server):
    s, _ = server
    page = get(s.port, "/")
    assert page.status == 200 and page.getheader("Content-Type").startswith("text/html")
    js, css = get(s.port, "/status.js"), get(s.port, "/status.css")
    for r, ctype in ((js, "text/javascript"), (css, "text/css")):
        assert r.status == 200 and r.getheader("Content-Type").startswith(ctype)
        assert len(r.body) > 500
    # one request: the script and the style sheet are in the page, verbatim
    assert b"<script>" + js.body + b"</script>" in page.body
    assert b"<style>" + css.body + b"</style>" in page.body
    # nothing from another origin (no CDN: no network at the user's site); the SVG namespace
    # is a name, not a fetch
    assert re.findall(rb"https?://[^\s\"']+", page.body) == [b"http://www.w3.org/2000/svg"]
    # the policy allows exactly these two inline blocks, nothing inline else, nothing elsewhere
    csp = page.getheader("Content-Security-Policy")
    assert f"script-src {_sha256_source(js.body)};" in csp
    assert f"style-src {_sha256_source(css.body)};" in csp
    assert "unsafe-inline" not in csp and "default-src 'none'" in csp and "connect-src 'self'" in csp


def test_page_carries_the_first_status_and_history_and_nothing_can_close_its_block():
    hostile = "</script><script>alert(1)</script>"
    src = FakeSource()
    app = StatusHttp(lambda: {**src(), "state_reason": hostile}, clock=lambda: 5.0)
    app.sample()
    code, _, page = app.route("GET", "/")
    assert code == 200
    m = re.search(rb'<script type="application/json" id="initial">(.*?)</script>', page, re.S)
    assert m is not None
    data = json.loads(m.group(1))
    assert data["status"] == json.loads(app.status_body()) and data["status"]["state_reason"] == hostile
    assert data["history"] == json.loads(app.history_body(0)) and data["history"]["seq"] == 1
    assert hostile.encode() not in page  # the value is inside the block, escaped
    assert app.route("GET", "/")[2] == page and src.calls == 1  # cached until the next sample
    app.sample()
    assert app.route("GET", "/")[2] != page


def test_status_json_is_the_status_socket_object(server):
    s, src = server
    r = get(s.port, "/status.json")
    assert r.status == 200 and r.getheader("Content-Type") == "application/json"
    assert r.getheader("Cache-Control") == "no-store"
    obj = json.loads(r.body)
    # the body is the status socket's encoding of one snapshot of the source
    assert 1 <= obj["calls"] <= src.calls
    assert r.body.decode() == status_json({**obj})


@pytest.mark.parametrize("path", ["/nope", "/status.json/x", "/../etc/passwd", "/data/status.js"])
def test_unknown_path_is_404(server, path):
    s, _ = server
    r = get(s.port, path)
    assert r.status == 404 and b"not found" in r.body


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH", "OPTIONS"])
def test_read_only_every_other_method_is_refused(server, method):
    s, _ = server
    before = json.loads(get(s.port, "/history.json").body)["seq"]
    r = get(s.port, "/status.json", method=method, body=b'{"heading_deg": 0}')
    assert r.status == 405 and r.getheader("Allow") == "GET, HEAD"
    assert r.getheader("Connection") == "close"
    # nothing changed: the source was not called for it, the history did not move
    assert json.loads(get(s.port, "/history.json").body)["seq"] == before


def test_head_has_get_headers_and_no_body(server):
    s, _ = server
    g, h = get(s.port, "/"), get(s.port, "/", method="HEAD")
    assert h.status == 200 and h.body == b""
    assert h.getheader("Content-Length") == g.getheader("Content-Length") == str(len(g.body))


def test_keep_alive_serves_several_requests_on_one_connection(server):
    s, _ = server
    c = http.client.HTTPConnection("127.0.0.1", s.port, timeout=5)
    try:
        for path in ("/", "/status.json", "/history.json", "/live.json?since=0", "/nope", "/status.js"):
            c.request("GET", path)
            r = c.getresponse()
            r.read()
            assert r.status == (404 if path == "/nope" else 200)
        assert s.call(lambda: s.srv.app.clients) == 1
    finally:
        c.close()


def test_malformed_request_is_400_and_closed(server):
    s, _ = server
    with socket.create_connection(("127.0.0.1", s.port), timeout=5) as c:
        c.sendall(b"GET / HTTP/1.1\r\nHost localhost\r\n\r\n")  # a header line without its colon
        data = b""
        while chunk := c.recv(4096):
            data += chunk
    assert data.startswith(b"HTTP/1.1 400 ")


def test_history_since_must_be_a_sequence_number(server):
    s, _ = server
    assert get(s.port, "/history.json?since=-1").status == 400
    assert get(s.port, "/history.json?since=abc").status == 400
    assert get(s.port, "/history.json?since=0").status == 200


def test_client_that_stops_mid_request_does_not_block_others(server):
    s, _ = server
    with socket.create_connection(("127.0.0.1", s.port), timeout=5) as slow:
        slow.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")  # never finishes its head
        assert get(s.port, "/status.json").status == 200


@settings(max_examples=300, deadline=None)
@given(target=st.text(max_size=80) | st.from_regex(r"/history\.json\?since=[0-9a-z%&=\[\]/]{0,6000}"))
def test_no_request_target_is_the_daemons_fault(target):
    """Whatever a client puts in the request line: a 200, 400 or 404, never an exception
    (which the server hands to the daemon's supervisor as a bug)."""
    app = _APP
    code, _, _ = app.route("GET", target)
    assert code in (200, 400, 404)


def test_a_huge_since_is_400_not_a_fault(server):
    s, _ = server
    r = get(s.port, "/history.json?since=" + "9" * 5000)  # past int()'s digit limit
    assert r.status == 400 and s.errors == []
    r = get(s.port, "//[::1/history.json")  # a target urlsplit would refuse
    assert r.status == 404 and s.errors == []


# ---------------------------------------------------------------- cost: one encode per snapshot
def test_many_clients_between_two_snapshots_cost_one_encode():
    src = FakeSource()
    app = StatusHttp(src, clock=lambda: 1000.0)
    app.sample()
    bodies = {app.status_body() for _ in range(20)}
    histories = {app.history_body(0) for _ in range(20)}
    assert len(bodies) == 1 and len(histories) == 1
    assert app.cache.encodes == 2 and src.calls == 1
    app.sample()  # the next second: one new snapshot, the old bodies gone
    assert json.loads(app.status_body())["calls"] == 2
    assert json.loads(app.history_body(0))["seq"] == 2
    assert app.cache.encodes == 4 and src.calls == 2


# ---------------------------------------------------------------- the history ring
def test_history_is_a_bounded_ring_with_sequence_numbers():
    h = History(maxlen=5)
    for i in range(12):
        h.add(100.0 + i, {"heading_deg": float(i), "base_motion": "still", "other": i})
    assert len(h) == 5 and h.seq == 12
    rows = h.since(0)
    assert rows.seq == 12 and rows.columns["t_s"] == [107.0, 108.0, 109.0, 110.0, 111.0]
    assert rows.columns["heading_deg"] == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert set(rows.columns) == {"t_s", *HISTORY_KEYS}  # only the history's keys
    assert h.since(10).columns["heading_deg"] == [10.0, 11.0]
    assert h.since(12).columns["t_s"] == [] and h.since(99).columns["t_s"] == []
    assert h.since(3).columns["heading_deg"] == [7.0, 8.0, 9.0, 10.0, 11.0]  # older ones are gone


def test_history_holds_one_hour_at_most_however_long_it_runs():
    app = StatusHttp(FakeSource(), clock=lambda: 0.0)
    for _ in range(HISTORY_LEN + 1500):
        app.sample()
    doc = json.loads(app.history_body(0))
    assert len(app.history) == HISTORY_LEN == doc["max_len"]
    assert doc["seq"] == HISTORY_LEN + 1500 and len(doc["heading_deg"]) == HISTORY_LEN
    assert doc["heading_deg"][0] == 10.0 + 1501  # the oldest kept: sample 1501


def test_live_json_is_the_status_and_the_new_history_in_one(server):
    s, _ = server
    s.call(s.srv.app.sample)
    doc = json.loads(get(s.port, "/live.json?since=1").body)
    assert set(doc) == {"status", "history"}
    n = doc["history"]["seq"]
    assert n >= 2 and len(doc["history"]["t_s"]) == n - 1  # the samples after the first
    assert doc["status"]["heading_deg"] == doc["history"]["heading_deg"][-1]  # the same snapshot
    assert get(s.port, "/live.json?since=x").status == 400


def test_history_json_through_the_server(server):
    s, _ = server
    s.call(s.srv.app.sample)  # a second sample beside the sampler's first
    doc = json.loads(get(s.port, "/history.json").body)
    n = doc["seq"]
    assert n >= 2 and len(doc["t_s"]) == n and doc["period_s"] == 1.0
    assert all(m == "still" for m in doc["base_motion"])
    assert (
        json.loads(get(s.port, f"/history.json?since={n - 1}").body)["heading_deg"] == doc["heading_deg"][-1:]
    )


# ---------------------------------------------------------------- errors
def test_a_snapshot_that_raises_is_a_500_and_the_daemons_fault():
    def boom() -> dict[str, Any]:
        raise RuntimeError("bug in status_dict")

    s = ServerThread(boom)
    try:
        r = get(s.port, "/status.json")
        assert r.status == 500 and b"bug" not in r.body  # no internals to the client
        # the sampler's failure and the request's, both handed to the daemon's supervisor
        assert len(s.errors) == 2 and all("bug in status_dict" in str(e) for e in s.errors)
        page = get(s.port, "/")  # the page itself still loads, without its first data
        assert page.status == 200 and b'<script type="application/json" id="initial"></script>' in page.body
        assert len(s.errors) == 3 and "bug in status_dict" in str(s.errors[-1])
    finally:
        s.close()


def test_port_in_use_is_a_clear_75():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]

        async def start() -> None:
            await start_status_http("127.0.0.1", port, FakeSource())

        with pytest.raises(PortInUse) as ei:
            asyncio.run(start())
    assert f"status.http.listen = '127.0.0.1:{port}'" in str(ei.value) and "in use" in str(ei.value)
    assert exit_code(ei.value) == EX_TEMPFAIL


def test_an_address_not_of_this_host_is_a_78_naming_the_key():
    async def start() -> None:
        await start_status_http("192.0.2.1", 8080, FakeSource())  # TEST-NET-1: on no interface here

    with pytest.raises(ConfigError) as ei:
        asyncio.run(start())
    assert "status.http.listen" in str(ei.value) and exit_code(ei.value) == EX_CONFIG


def test_no_ip_under_the_shipped_sandbox_says_which_drop_in(monkeypatch):
    """The shipped unit's RestrictAddressFamilies= makes socket(AF_INET) fail with
    EAFNOSUPPORT: the refusal points at the drop-in."""

    async def no_ip(*_a: Any, **_k: Any) -> None:
        raise OSError(errno.EAFNOSUPPORT, os.strerror(errno.EAFNOSUPPORT))

    monkeypatch.setattr(asyncio, "start_server", no_ip)
    with pytest.raises(ConfigError) as ei:
        asyncio.run(start_status_http("127.0.0.1", 8080, FakeSource()))
    msg = str(ei.value)
    assert "status.http.listen" in msg and "RestrictAddressFamilies" in msg and "status-page.md" in msg
    assert exit_code(ei.value) == EX_CONFIG


# ---------------------------------------------------------------- [status.http] in the config
def _cfg(tmp_path, listen: str | None):
    p = fog_config(tmp_path, "/dev/null", channel="x")
    if listen is not None:
        p.write_text(p.read_text() + f'\n[status.http]\nlisten = "{listen}"\n')
    return p


def test_absent_table_means_no_page(tmp_path):
    assert load_config(_cfg(tmp_path, None)).status.http is None


@pytest.mark.parametrize(
    ("listen", "address"),
    [
        ("127.0.0.1:8080", ("127.0.0.1", 8080)),
        ("[::1]:80", ("::1", 80)),
        ("localhost:65535", ("localhost", 65535)),
    ],
)
def test_good_addresses(tmp_path, listen, address):
    assert load_config(_cfg(tmp_path, listen)).status.http.address == address


@pytest.mark.parametrize(
    "listen",
    [
        "127.0.0.1",
        ":8080",
        "127.0.0.1:0",
        "127.0.0.1:70000",
        "127.0.0.1:http",
        "::1:8080",
        "[127.0.0.1]:80",
        "example.com:8080",
        "127.0.0.1:\uff18\uff10",
        "300.1.1.1:80",
    ],
)
def test_bad_addresses_are_refused_naming_the_key(tmp_path, listen):
    with pytest.raises(ConfigError) as ei:
        load_config(_cfg(tmp_path, listen))
    assert any(key == "status.http.listen" for key, _ in ei.value.problems), ei.value.problems


def test_the_listen_key_is_required_in_the_table(tmp_path):
    p = fog_config(tmp_path, "/dev/null", channel="x")
    p.write_text(p.read_text() + "\n[status.http]\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert "status.http.listen" in str(ei.value)


def test_a_reload_cannot_move_the_page(tmp_path):
    a = load_config(_cfg(tmp_path / "a", "127.0.0.1:8080"))
    # (status_served False: the configs' status sockets differ, in their own directories)
    check_reload(a, load_config(_cfg(tmp_path / "b", "127.0.0.1:8080")), False)  # unchanged: fine
    for other in (
        load_config(_cfg(tmp_path / "c", "127.0.0.1:8081")),
        load_config(_cfg(tmp_path / "d", None)),
    ):
        with pytest.raises(ConfigError, match=r"status\.http: cannot change on a reload"):
            check_reload(a, other, False)


# ---------------------------------------------------------------- the daemon
def test_daemon_refuses_a_port_in_use_with_75_and_no_traceback(short_dir):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        cfg = fog_config(short_dir, str(short_dir / "tty"), channel=f"sp-{uuid.uuid4().hex[:8]}")
        cfg.write_text(cfg.read_text() + f'\n[status.http]\nlisten = "127.0.0.1:{port}"\n')
        p = DaemonProc(cfg, short_dir)
        try:
            rc = p.wait(20.0)
        finally:
            p.close()
    assert rc == EX_TEMPFAIL, p.stderr
    assert f"status.http.listen = '127.0.0.1:{port}'" in p.stderr and "in use" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert p.notes.times("READY=1") == []
    with contextlib.suppress(FileNotFoundError):
        assert not (short_dir / "status.sock").exists()


def test_the_page_serves_across_a_reload_and_stops_with_the_daemon(short_dir):
    """In-process daemon (no input data needed): the page answers with the daemon's status,
    still after a SIGHUP reload (the new pipeline's), and its port is free after the stop."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    cfg_path = fog_config(short_dir, str(short_dir / "tty"), channel=f"sp-{uuid.uuid4().hex[:8]}")
    cfg_path.write_text(cfg_path.read_text() + f'\n[status.http]\nlisten = "127.0.0.1:{port}"\n')
    d = DaemonThread(load_config(cfg_path), status_socket=False)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                first = json.loads(get(port, "/status.json").body)
                break
            except OSError:
                assert time.monotonic() < deadline and d.alive, "the page never answered"
                time.sleep(0.1)
        assert first["pid"] == os.getpid() and first["reloads"] == 0
        svc = d.service
        assert asyncio.run_coroutine_threadsafe(svc.reload(), svc.state.loop).result(20.0)
        deadline = time.monotonic() + 5
        while json.loads(get(port, "/status.json").body)["reloads"] != 1:
            assert time.monotonic() < deadline, "the page still shows the old status"
            time.sleep(0.2)
    finally:
        assert d.stop(10.0) == 0
    with socket.socket() as again:  # the daemon let the port go (no listener left on it)
        again.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # closed connections may linger
        again.bind(("127.0.0.1", port))
        again.listen()
