"""NMEA 0183 over Ethernet and to a file: ``[output.nmea0183] url = "udp://..."``,
``"tcp://..."``, ``"file:..."``.

Everything the outputs send is read back by plain sockets and decoded by readers that do not
share the project's code: pynmea2 (HDT, ROT; THS declared here as a pynmea2 sentence class,
since pynmea2 has none), a gpsd-style parser written here from the sentence format
(``$``, talker, type, fields, ``*hh`` XOR checksum, CR LF) and an IEC 61162-450 framing
parser written here from the public description of the datagram (``UdPbC`` NUL header, TAG
block with its own checksum, then sentences)."""

from __future__ import annotations

import contextlib
import errno
import math
import re
import socket
import time
from collections.abc import Callable
from functools import reduce
from pathlib import Path

import pynmea2
import pytest

from gyroservice.config import ConfigError, load_config
from gyroservice.daemon.commands import replay
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.nmea0183_net import NetOptions, TcpServer, UdpSender, parse_url
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.output.registry import build_outputs
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from tests.helpers.harness import capture_config

VALID = Integrity(Verdict.VALID)
HEADING_DEG, RATE_DEG_MIN = 123.4, -42.0


class THS(pynmea2.TalkerSentence):  # type: ignore[misc]  # pynmea2 1.19 has no THS
    """``$--THS,x.x,a``: true heading, mode."""

    fields = (("Heading", "heading", float), ("Mode", "mode"))


def _snapshot(heading_deg: float = HEADING_DEG) -> Snapshot:
    return Snapshot(
        state=DaemonState.ALIGNED,
        heading_rad=math.radians(heading_deg),
        rate_rad_s=math.radians(RATE_DEG_MIN / 60.0),
    )


# ------------------------------------------------------------------ independent readers
_GPSD_RE = re.compile(rb"\$([A-Z]{2})([A-Z]{3}),([^*\r\n]*)\*([0-9A-F]{2})\r\n")


def gpsd_style(line: bytes) -> tuple[str, str, list[str]]:
    """(talker, sentence type, fields) of one CR LF terminated sentence, the way gpsd's
    NMEA driver takes it apart: leading ``$``, two-letter talker, three-letter type, comma
    fields, ``*hh`` = XOR of the bytes between ``$`` and ``*``, at most 82 bytes."""
    assert len(line) <= 82, line
    m = _GPSD_RE.fullmatch(line)
    assert m is not None, line
    body = line[1 : line.index(b"*")]
    assert reduce(lambda a, b: a ^ b, body, 0) == int(m.group(4), 16), line
    return m.group(1).decode(), m.group(2).decode(), m.group(3).decode().split(",")


def check_block(data: bytes, talker: str = "HE") -> dict[str, list[str]]:
    """The THS/HDT/ROT block in ``data``: each line through both readers, the fields by type."""
    lines = data.split(b"\r\n")
    assert lines[-1] == b""
    out: dict[str, list[str]] = {}
    for raw in lines[:-1]:
        line = raw + b"\r\n"
        tk, kind, fields = gpsd_style(line)
        assert tk == talker
        msg = pynmea2.parse(raw.decode("ascii"), check=True)
        assert msg.talker == talker and msg.sentence_type == kind
        if kind == "HDT":
            assert float(msg.heading) == pytest.approx(float(fields[0]))
        out[kind] = fields
    return out


def _assert_heading(block: dict[str, list[str]]) -> None:
    assert sorted(block) == ["HDT", "ROT", "THS"]
    assert block["THS"] == [f"{HEADING_DEG:.1f}", "A"]
    assert block["HDT"] == [f"{HEADING_DEG:.1f}", "T"]
    assert float(block["ROT"][0]) == pytest.approx(RATE_DEG_MIN, abs=0.05) and block["ROT"][1] == "A"


_TAG_RE = re.compile(rb"\\([^*\\]*)\*([0-9A-F]{2})\\")


def iec61162_450(datagram: bytes) -> tuple[dict[str, str], bytes]:
    """(TAG fields, sentences) of an IEC 61162-450 datagram, from the public description:
    6-byte header ``UdPbC`` + NUL, a TAG block ``\\k:v,k:v*hh\\`` whose checksum is the XOR
    of its body, then the sentences."""
    assert datagram[:6] == b"UdPbC\x00", datagram[:8]
    m = _TAG_RE.match(datagram, 6)
    assert m is not None, datagram
    assert reduce(lambda a, b: a ^ b, m.group(1), 0) == int(m.group(2), 16)
    fields = dict(f.split(":", 1) for f in m.group(1).decode("ascii").split(","))
    return fields, datagram[m.end() :]


# ------------------------------------------------------------------ helpers
@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def _config(tmp_path: Path, table: str) -> Path:
    return capture_config(tmp_path, f"\n[output.nmea0183]\nenabled = true\n{table}\n")


def _writer(cfg) -> Nmea0183Writer:
    outputs = build_outputs(cfg)
    writer = outputs["nmea0183"]
    assert isinstance(writer, Nmea0183Writer)
    return writer


# ------------------------------------------------------------------ UDP
def test_an_udp_url_in_the_config_sends_the_sentences(tmp_path, receiver):
    """The config accepts ``udp://``; the output it builds must send there (it did not: the
    URL went to pyserial, which knows no udp://, and the output stayed closed)."""
    port = receiver.getsockname()[1]
    cfg = load_config(_config(tmp_path, f'url = "udp://127.0.0.1:{port}"'))
    writer = _writer(cfg)
    try:
        writer.update(_snapshot(), VALID)
        assert writer.poll(100.0) > 0
        assert not writer.in_failure
        data, _ = receiver.recvfrom(4096)
    finally:
        writer.close()
    _assert_heading(check_block(data))


def test_udp_rate_is_the_serial_rate(receiver):
    port = receiver.getsockname()[1]
    url = f"udp://127.0.0.1:{port}"
    from gyroservice.output.nmea0183_net import port_factory

    writer = Nmea0183Writer(url, rate_hz=10.0, serial_factory=port_factory())
    try:
        sent = 0
        for k in range(200):  # 2 s of 100 Hz polls, a new solution each
            writer.update(_snapshot(), VALID)
            sent += writer.poll(10.0 + k * 0.01) > 0
        got = []
        receiver.settimeout(0.5)
        for _ in range(sent):
            got.append(receiver.recvfrom(4096)[0])
    finally:
        writer.close()
    assert sent == 20 and len(got) == 20  # 10 Hz for 2 s, one datagram per block
    for data in got:
        _assert_heading(check_block(data))


def test_iec61162_450_datagram(tmp_path, receiver):
    port = receiver.getsockname()[1]
    cfg = load_config(
        _config(
            tmp_path,
            f'url = "udp://127.0.0.1:{port}"\niec61162_450 = true\nsource = "HE0007"\nline_count = true',
        )
    )
    writer = _writer(cfg)
    before = time.time()
    try:
        for k in range(3):
            writer.update(_snapshot(), VALID)
            writer.poll(100.0 + k)
        datagrams = [receiver.recvfrom(4096)[0] for _ in range(3)]
    finally:
        writer.close()
    after = time.time()
    for k, dg in enumerate(datagrams):
        tag, sentences = iec61162_450(dg)
        assert tag["s"] == "HE0007"
        assert int(before) <= int(tag["c"]) <= int(after)  # UNIX time, s
        assert tag["n"] == str(k + 1)
        _assert_heading(check_block(sentences))


def test_iec61162_450_default_source_is_the_talker(tmp_path, receiver):
    port = receiver.getsockname()[1]
    cfg = load_config(
        _config(tmp_path, f'url = "udp://127.0.0.1:{port}"\niec61162_450 = true\ntalker = "IN"')
    )
    writer = _writer(cfg)
    try:
        writer.update(_snapshot(), VALID)
        writer.poll(1.0)
        tag, sentences = iec61162_450(receiver.recvfrom(4096)[0])
    finally:
        writer.close()
    assert tag["s"] == "IN0001" and "n" not in tag
    assert sorted(check_block(sentences, "IN")) == ["HDT", "ROT", "THS"]


def test_broadcast_and_multicast_options():
    bcast = UdpSender("255.255.255.255", 10110)
    flagged = UdpSender("127.0.0.1", 10110, NetOptions(broadcast=True))
    plain = UdpSender("127.0.0.1", 10110)
    mcast = UdpSender("239.192.0.1", 60001, NetOptions(multicast_ttl=3))
    mcast1 = UdpSender("239.192.0.1", 60001)
    try:
        assert bcast.broadcast and flagged.broadcast and not plain.broadcast
        s = mcast._sock
        assert s is not None and mcast1._sock is not None
        assert s.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 3
        assert mcast1._sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 1
        assert s.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP) == 1
    finally:
        for x in (bcast, flagged, plain, mcast, mcast1):
            x.close()


class _Unreachable:
    """A socket whose sends fail as on a host with no route (ENETUNREACH)."""

    def __init__(self) -> None:
        self.tries = 0

    def sendto(self, data: bytes, addr: object) -> int:
        self.tries += 1
        raise OSError(errno.ENETUNREACH, "Network is unreachable")

    def close(self) -> None:
        pass


def test_udp_send_errors_are_counted_and_retried(receiver):
    from gyroservice.output.nmea0183_net import port_factory

    port = receiver.getsockname()[1]
    writer = Nmea0183Writer(f"udp://127.0.0.1:{port}", rate_hz=10.0, serial_factory=port_factory())
    sender = writer.port
    assert isinstance(sender, UdpSender)
    real, fake = sender._sock, _Unreachable()
    sender._sock = fake  # type: ignore[assignment]
    try:
        writer.update(_snapshot(), VALID)
        for k in range(5):  # never raises
            assert writer.poll(1.0 + 0.1 * k) == 0
        assert fake.tries == 5 and writer.write_errors.count == 5 and writer.in_failure
        sender._sock = real  # the route is back: the next due block goes out
        assert writer.poll(1.5) > 0 and not writer.in_failure
        _assert_heading(check_block(receiver.recvfrom(4096)[0]))
    finally:
        sender._sock = real
        writer.close()


# ------------------------------------------------------------------ TCP
def _drain(sock: socket.socket, into: bytearray) -> None:
    while True:
        try:
            chunk = sock.recv(65536)
        except BlockingIOError:
            return
        if not chunk:
            return
        into += chunk


def test_tcp_server_many_clients_and_one_that_never_reads():
    cap = 8 * 1024
    server = TcpServer("127.0.0.1", 0, NetOptions(client_buffer_bytes=cap))
    readers = [socket.create_connection(server.address) for _ in range(6)]
    stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(server.address)
    for r in readers:
        r.setblocking(False)
    got = [bytearray() for _ in readers]
    writer = Nmea0183Writer("tcp", rate_hz=20.0, serial_factory=lambda *a, **k: server)
    try:
        deadline = time.monotonic() + 5.0
        while server.clients < 7 and time.monotonic() < deadline:
            server.accept()
        assert server.clients == 7
        peak = 0
        polls = 4000  # 200 s of 20 Hz: ~230 kB a client, far more than the stalled one holds
        for k in range(polls):
            writer.update(_snapshot(), VALID)
            assert writer.poll(k * 0.05) > 0
            peak = max(peak, server.pending_bytes())
            for r, buf in zip(readers, got, strict=True):
                _drain(r, buf)
        time.sleep(0.05)
        writer.update(_snapshot(), VALID)
        writer.poll(polls * 0.05)
        for r, buf in zip(readers, got, strict=True):
            _drain(r, buf)
        assert server.clients_dropped == 1 and server.clients == 6  # only the stalled one went
        assert peak <= 7 * cap  # memory bounded by the per-client buffer
        block = writer.sentences(0.0).encode()
        for buf in got:
            assert len(buf) == (polls + 1) * len(block)  # every reader got every block, in order
            lines = bytes(buf).split(b"\r\n")[:-1]
            assert len(lines) == 3 * (polls + 1)
            for i in range(0, len(lines), 600):  # a sample through both readers
                _assert_heading(check_block(b"\r\n".join(lines[i : i + 3]) + b"\r\n"))
    finally:
        writer.close()
        for r in readers:
            r.close()
        stalled.close()


def test_tcp_url_in_the_config_serves_clients(tmp_path):
    cfg = load_config(_config(tmp_path, 'url = "tcp://:0"\nrate_hz = 20'))
    writer = _writer(cfg)
    try:
        server = writer.port
        assert isinstance(server, TcpServer)
        assert server.address[0] == "127.0.0.1"  # an empty host binds localhost only
        client = socket.create_connection(server.address, timeout=2.0)
        writer.update(_snapshot(), VALID)
        writer.poll(1.0)
        data = b""
        while data.count(b"\r\n") < 3:
            data += client.recv(4096)
        client.close()
        _assert_heading(check_block(data))
        for k in range(3):  # the closed client is let go (the send after its RST), the server runs on
            time.sleep(0.02)
            writer.update(_snapshot(), VALID)
            assert writer.poll(1.05 + 0.05 * k) > 0
        assert server.clients == 0 and server.clients_dropped == 0 and not writer.in_failure
    finally:
        writer.close()


def test_tcp_max_clients():
    server = TcpServer("127.0.0.1", 0, NetOptions(max_clients=2))
    socks = [socket.create_connection(server.address) for _ in range(3)]
    try:
        time.sleep(0.05)
        server.accept()
        assert server.clients == 2 and server.clients_refused == 1
    finally:
        for s in socks:
            s.close()
        server.close()


# ------------------------------------------------------------------ config
@pytest.mark.parametrize(
    "url, key_text",
    [
        ("udp://:10110", "needs a destination host"),
        ("udp://127.0.0.1:99999", "port must be a number"),
        ("udp://127.0.0.1:10110/x", "HOST:PORT only"),
        ("udpp://127.0.0.1:10110", "unknown URL scheme"),
        ("file:", "needs a path"),
    ],
)
def test_bad_urls_are_refused_at_config_time(tmp_path, url, key_text):
    with pytest.raises(ConfigError) as e:
        load_config(_config(tmp_path, f'url = "{url}"'))
    assert "output.nmea0183.url" in str(e.value) and key_text in str(e.value)


def test_bad_tag_source_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"output\.nmea0183\.source"):
        load_config(_config(tmp_path, 'url = "udp://127.0.0.1:10110"\nsource = "HE1"'))


def test_the_line_rate_check_is_for_serial_lines_only(tmp_path):
    table = 'url = "udp://127.0.0.1:10110"\nrate_hz = 20\nbaudrate = 4800'
    assert load_config(_config(tmp_path, table)).output.nmea0183.rate_hz == 20
    with pytest.raises(ConfigError, match="rate_hz"):
        load_config(_config(tmp_path, 'url = "/dev/ttyUSB0"\nrate_hz = 20\nbaudrate = 4800'))


def test_over_the_network_up_to_50_hz_on_a_serial_line_up_to_20(tmp_path):
    """IEC 61162-1 carries heading at 1..20 Hz on a serial line; over UDP / TCP / a file
    the rate goes to 50 Hz (attitude readers on a bridge network)."""
    for url in ("udp://127.0.0.1:10110", "tcp://:10110", "file:h.nmea"):
        assert load_config(_config(tmp_path, f'url = "{url}"\nrate_hz = 50')).output.nmea0183.rate_hz == 50
    with pytest.raises(ConfigError, match=r"rate_hz.*serial line"):
        load_config(_config(tmp_path, 'url = "/dev/ttyUSB0"\nrate_hz = 25\nbaudrate = 115200'))
    with pytest.raises(ConfigError, match="rate_hz"):
        load_config(_config(tmp_path, 'url = "udp://127.0.0.1:10110"\nrate_hz = 51'))


def test_url_forms():
    assert parse_url("/dev/ttyUSB0") is None and parse_url("socket://h:1") is None
    u = parse_url("udp://192.168.1.255")
    assert u is not None and (u.scheme, u.host, u.port) == ("udp", "192.168.1.255", 10110)
    t = parse_url("tcp://:2000")
    assert t is not None and (t.host, t.port) == ("127.0.0.1", 2000)
    t6 = parse_url("tcp://[::1]:2000")
    assert t6 is not None and t6.host == "::1" and str(t6) == "tcp://[::1]:2000"
    f = parse_url("file:///var/x.nmea")
    assert f is not None and f.path == "/var/x.nmea"


# ------------------------------------------------------------------ file: in replay
def test_replay_writes_the_file_output_data_clocked(tmp_path):
    from gyroservice.drivers import make_driver
    from gyroservice.earth import Site
    from gyroservice.samples import ImuBlock
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    cfg = load_config(_config(tmp_path, 'url = "file:heading.nmea"\nrate_hz = 5'))
    assert cfg.output.nmea0183.url == f"file:{tmp_path / 'heading.nmea'}"  # relative to the config
    duration_s = 20.0
    site = Site.from_deg(45.0, 7.0, 100.0)
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    b = ImuBlock.concat(
        list(simulate_static(Pose(site, 0.0, 0.0, math.radians(30.0)), err, 200.0, duration_s, seed=3))
    )
    (tmp_path / "cap.bin").write_bytes(make_driver("kvh1750", 200.0, {}).encode(b))
    pipe, pub = replay(cfg, str(tmp_path / "cap.bin"))
    assert pub is None  # no NMEA 2000 configured
    lines = (tmp_path / "heading.nmea").read_bytes().split(b"\r\n")
    assert lines[-1] == b""
    kinds = [gpsd_style(line + b"\r\n")[1] for line in lines[:-1]]
    n_ths = kinds.count("THS")
    # 5 Hz of data time (not of wall time: the replay runs far faster than real time)
    assert abs(n_ths - duration_s * 5) <= 2 and kinds.count("HDT") == n_ths == kinds.count("ROT")
    ths = [line for line in lines if line.startswith(b"$HETHS")]
    valid = [pynmea2.parse(t.decode(), check=True) for t in ths if t.endswith(b"A") or b",A*" in t]
    assert pipe.state == "ALIGNED" and valid  # the heading came out once aligned
    assert all(abs(((m.heading - 30.0 + 180) % 360) - 180) < 5 for m in valid)
    # a second replay starts the file afresh
    replay(cfg, str(tmp_path / "cap.bin"))
    assert (tmp_path / "heading.nmea").read_bytes().count(b"$HETHS") == n_ths


def test_replay_refuses_a_file_it_did_not_create(tmp_path):
    (tmp_path / "cap.bin").write_bytes(b"")
    cfg = load_config(_config(tmp_path, 'url = "file:heading.nmea"'))
    (tmp_path / "heading.nmea").write_text("someone else's\n")  # exists, not made by gyroservice
    with pytest.raises(OSError, match=r"output\.nmea0183\.url"):
        replay(cfg, str(tmp_path / "cap.bin"))
    assert (tmp_path / "heading.nmea").read_text() == "someone else's\n"


# ------------------------------------------------------------------ through the daemon
def test_the_daemon_sends_its_heading_over_udp_and_tcp(tmp_path, receiver):
    """The daemon's own loop (GyroService: pipeline, integrity, outputs poll task) with the
    0183 output on UDP, then on the TCP server: what arrives is the daemon's heading."""
    import asyncio

    from gyroservice.daemon.service import GyroService
    from gyroservice.earth import Site
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    def run(table: str, read: Callable[[GyroService], bytes]) -> tuple[bytes, str]:
        cfg = load_config(_config(tmp_path, table + "\nrate_hz = 20"))
        svc = GyroService(cfg, status_socket=False, install_signals=False)
        svc.build_outputs()
        pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, math.radians(30.0))
        for b in simulate_static(
            pose, ImuErrors.from_profile(cfg.sensor_profile, None), 200.0, 12.0, block_s=0.5
        ):
            svc.pipeline.process(b)
            svc.deliver()
        assert svc.integrity.heading_out

        async def poll_a_while() -> bytes:
            task = asyncio.create_task(svc.poll_task())
            try:
                return await asyncio.get_running_loop().run_in_executor(None, read, svc)
            finally:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task

        try:
            data = asyncio.run(poll_a_while())
        finally:
            svc.outputs.close()
        return data, svc.status_dict()["ths_mode"]

    def heading_of(data: bytes, mode: str) -> float:
        first = data[: data.index(b"\r\n") + 2]
        _, kind, fields = gpsd_style(first)
        assert kind == "THS" and fields[1] == mode
        msg = pynmea2.parse(first.decode().strip(), check=True)
        return (float(msg.heading) - 30.0 + 180.0) % 360.0 - 180.0

    port = receiver.getsockname()[1]
    data, mode = run(f'url = "udp://127.0.0.1:{port}"', lambda svc: receiver.recvfrom(4096)[0])
    assert abs(heading_of(data, mode)) < 5.0

    def tcp_read(svc: GyroService) -> bytes:
        server = svc.outputs["nmea0183"].port  # type: ignore[attr-defined]
        with socket.create_connection(server.address, timeout=2.0) as c:
            got = b""
            while got.count(b"\r\n") < 3:
                got += c.recv(4096)
        return got

    data, mode = run('url = "tcp://:0"', tcp_read)
    assert abs(heading_of(data, mode)) < 5.0
