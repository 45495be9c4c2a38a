"""Publishers on python-can's ``virtual`` bus and pyserial's ``loop://``, fake clock."""

from __future__ import annotations

import itertools
import logging
import math
import uuid

import can
import pytest
import serial

from gyroservice.integrity import INVALID, Integrity, IntegrityRule, Verdict
from gyroservice.output import candump as candump_files
from gyroservice.output.address import ClaimState
from gyroservice.output.publisher import Nmea0183Writer, Nmea2000Publisher
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import candump, nmea0183
from gyroservice.wire import nmea2000 as n2k

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

NAME = n2k.IsoName(unique_number=4242)
STEP_S = 0.01


class WallClock:
    def __init__(self) -> None:
        self.t = 1700000000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig(tmp_path):
    channel = f"test-{uuid.uuid4().hex[:8]}"
    wall = WallClock()
    pub = Nmea2000Publisher(
        channel=channel, interface="virtual", name=NAME, log=tmp_path / "sent.log", wall_clock=wall
    )
    rx = can.Bus(interface="virtual", channel=channel)
    yield pub, rx, wall, tmp_path / "sent.log"
    pub.close()
    rx.shutdown()


def drain(rx, t, out):
    while (msg := rx.recv(timeout=0.0)) is not None:
        out.append((t, msg))


def run(pub, rx, wall, t0, t1, out, update=None):
    """Poll every 10 ms over [t0, t1); ``update(t)`` is called before each poll."""
    n = round((t1 - t0) / STEP_S)
    for k in range(n):
        t = t0 + k * STEP_S
        wall.t = 1700000000.0 + t
        if update is not None:
            update(t)
        pub.poll(t)
        drain(rx, t, out)


#: the daemon's rule at its default limit (the publisher only reads its verdict)
RULE = IntegrityRule(math.radians(0.5))


def aligned_update(pub, heading=1.0, state=DaemonState.ALIGNED):
    def update(t):
        pub.update(
            Snapshot(state, heading, -4.3634e-4, math.radians(-3.25), math.radians(2.5), heading, 100, 0.002),
            RULE.judge(state, heading, 0.002),
        )

    return update


def pgn_of(msg):
    return n2k.parse_can_id(msg.arbitration_id).pgn


def test_schedule_claim_first_rates_sid_and_log(rig):
    pub, rx, wall, log_path = rig
    got = []
    run(pub, rx, wall, 0.0, 10.0, got, aligned_update(pub))
    assert got, "nothing received"
    _t_first, first = got[0]
    assert pgn_of(first) == 60928 and first.arbitration_id & 0xFF == 35
    assert bytes(first.data) == NAME.to_bytes()
    data = [(t, m) for t, m in got if pgn_of(m) != 60928]
    assert min(t for t, _ in data) >= 0.25  # nothing before the claim settles

    by_pgn = {}
    for t, m in data:
        by_pgn.setdefault(pgn_of(m), []).append((t, m))
    heading_times = [t for t, _ in by_pgn[127250]]
    window = heading_times[-1] - heading_times[0]
    rate_hz = (len(heading_times) - 1) / window
    assert rate_hz == pytest.approx(10.0, rel=0.02)
    gaps = [b - a for a, b in itertools.pairwise(heading_times)]
    assert max(gaps) < 0.1 + STEP_S + 1e-9 and min(gaps) > 0.1 - STEP_S - 1e-9
    assert len(by_pgn[127251]) == len(by_pgn[127250])
    att_times = [t for t, _ in by_pgn[127257]]
    assert (len(att_times) - 1) / (att_times[-1] - att_times[0]) == pytest.approx(1.0, rel=0.02)
    assert len(by_pgn[n2k.PGN_GYRO_STATUS]) == len(att_times)
    assert len(by_pgn[126993]) == 1

    # SID increments per fix and is shared by 127250/127251 of the same fix
    sids = [m.data[0] for _, m in by_pgn[127250]]
    assert sids[:3] == [0, 1, 2]
    assert all((b - a) % 253 == 1 for a, b in itertools.pairwise(sids))
    assert [m.data[0] for _, m in by_pgn[127251]] == sids

    # values, checked with the independent decoder
    line = candump.format_line(by_pgn[127250][-1][1], "can0", 1.0)
    fields = {f.id: f.value for f in nmea2000_decoder.NMEA2000Decoder().decode(line).fields}
    assert fields["heading"] == pytest.approx(1.0, abs=1e-4)

    # the log holds exactly what was received, in candump -L format, channel name kept
    reader = candump_files.CandumpReader(log_path)
    logged = list(reader)
    assert reader.malformed == 0
    assert [(m.arbitration_id, bytes(m.data)) for m in logged] == [
        (m.arbitration_id, bytes(m.data)) for _, m in got
    ]
    assert all(m.channel == pub.channel for m in logged)
    text = log_path.read_text().splitlines()
    assert text[0].startswith("(1700000000.000000) " + pub.channel + " 18EEFF23#")
    assert pub.frames_sent == len(got)


def _headings(got):
    return [(t, int.from_bytes(bytes(m.data[1:3]), "little")) for t, m in got if pgn_of(m) == 127250]


def test_heading_only_while_the_verdict_lets_it_out(rig):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 2.0, got, aligned_update(pub, 1.0, DaemonState.ALIGNING))
    assert _headings(got) and all(raw == 0xFFFF for _, raw in _headings(got))
    # yaw in 127257 is withheld too; pitch/roll are sent
    att = [m for _, m in got if pgn_of(m) == 127257]
    assert att and all(bytes(m.data[1:3]) == b"\xff\x7f" for m in att)
    assert all(bytes(m.data[3:5]) != b"\xff\x7f" for m in att)
    got.clear()
    run(pub, rx, wall, 2.0, 3.0, got, aligned_update(pub, 1.0, DaemonState.ALIGNED))
    assert all(raw == 10000 for _, raw in _headings(got)[1:])
    got.clear()
    run(pub, rx, wall, 3.0, 4.0, got, aligned_update(pub, 1.0, DaemonState.MOTION))
    assert _headings(got) and all(raw == 0xFFFF for _, raw in _headings(got)[1:])
    got.clear()
    run(pub, rx, wall, 4.0, 5.0, got, aligned_update(pub, 1.0, DaemonState.FAULT))
    assert all(raw == 0xFFFF for _, raw in _headings(got))
    hb = [m for _, m in got if pgn_of(m) == 126993]
    assert all((m.data[3] >> 4) & 3 == n2k.EQUIPMENT_FAULT for m in hb)
    got.clear()
    # an estimated heading goes out as a valid one does (NMEA 2000 has no mode indicator)
    run(
        pub,
        rx,
        wall,
        5.0,
        6.0,
        got,
        lambda t: pub.update(
            Snapshot(DaemonState.DEGRADED, 1.0, 0.0, 0.0, 0.0, 1.0, 100, 0.1),
            Integrity(Verdict.ESTIMATED, "heading sigma above the limit"),
        ),
    )
    assert all(raw == 10000 for _, raw in _headings(got)[1:])
    got.clear()
    # the verdict, not the state, decides: an invalid verdict withholds an ALIGNED heading
    run(
        pub,
        rx,
        wall,
        6.0,
        7.0,
        got,
        lambda t: pub.update(Snapshot(DaemonState.ALIGNED, 1.0, 0.0, 0.0, 0.0, 1.0, 100, 0.002), INVALID),
    )
    assert _headings(got) and all(raw == 0xFFFF for _, raw in _headings(got)[1:])


def test_update_refuses_what_is_not_a_state_or_a_verdict(rig):
    pub, *_ = rig
    with pytest.raises(TypeError, match="DaemonState"):
        pub.update(Snapshot("aligned", 1.0), INVALID)
    with pytest.raises(TypeError, match="Integrity"):
        pub.update(Snapshot(DaemonState.ALIGNED, 1.0), "valid")


def test_stale_solution_goes_not_available(rig):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 1.0, got, aligned_update(pub))
    assert _headings(got)[-1][1] == 10000
    got.clear()
    run(pub, rx, wall, 1.0, 3.0, got)  # daemon stops calling update()
    late = [(t, raw) for t, raw in _headings(got) if t > 2.0 + 0.02]
    assert late and all(raw == 0xFFFF for _, raw in late)
    rates = [m for t, m in got if pgn_of(m) == 127251 and t > 2.02]
    assert all(bytes(m.data[1:5]) == b"\xff\xff\xff\x7f" for m in rates)


def test_answers_iso_request(rig):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 0.5, got, aligned_update(pub))
    got.clear()
    rx.send(n2k.to_can_message(n2k.encode_iso_request(60928, source=0x50, destination=35)))
    pub.poll(0.5)
    drain(rx, 0.5, got)
    claims = [m for _, m in got if pgn_of(m) == 60928]
    assert len(claims) == 1 and bytes(claims[0].data) == NAME.to_bytes()


def test_address_conflict_moves_source(rig):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 0.5, got, aligned_update(pub))
    winner = n2k.IsoName(unique_number=1)
    rx.send(n2k.to_can_message(n2k.encode_address_claim(winner, 35)))
    got.clear()
    run(pub, rx, wall, 0.5, 1.5, got, aligned_update(pub))
    assert pub.source_address == 36 and pub.claim_state is ClaimState.CLAIMED
    first = got[0][1]
    assert pgn_of(first) == 60928 and first.arbitration_id & 0xFF == 36
    assert {m.arbitration_id & 0xFF for _, m in got} == {36}
    assert min(t for t, m in got if pgn_of(m) == 127250) >= 0.5 + 0.25


def test_send_failures_counted_logged_once_and_reopen(rig, caplog):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 0.5, got, aligned_update(pub))
    sent_ok = pub.frames_sent

    def broken_send(msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full")

    pub._bus.send = broken_send
    with caplog.at_level(logging.WARNING, logger="gyroservice.output.publisher"):
        run(pub, rx, wall, 0.5, 1.5, got, aligned_update(pub))
    assert pub.failed_sends >= 20 and pub.frames_sent == sent_ok and pub.in_failure
    warnings = [r for r in caplog.records if "failed" in r.getMessage()]
    assert len(warnings) == 1

    assert pub.reopen() is True
    got.clear()
    run(pub, rx, wall, 1.5, 2.5, got, aligned_update(pub))
    assert pgn_of(got[0][1]) == 60928  # re-claims after reopen
    assert any(pgn_of(m) == 127250 for _, m in got)
    assert pub.frames_sent > sent_ok and not pub.in_failure


def test_oserror_and_closed_bus_do_not_raise(rig):
    pub, rx, wall, _ = rig
    got = []
    run(pub, rx, wall, 0.0, 0.5, got, aligned_update(pub))

    def os_fail(msg, timeout=None):
        raise OSError(105, "No buffer space available")

    pub._bus.send = os_fail
    pub.poll(0.6)
    pub._shutdown_bus()
    before = pub.failed_sends
    pub.poll(0.7)
    assert pub.failed_sends > before and not pub.bus_open


def test_custom_priorities_and_source(tmp_path):
    channel = f"test-{uuid.uuid4().hex[:8]}"
    rx = can.Bus(interface="virtual", channel=channel)
    pub = Nmea2000Publisher(
        channel=channel,
        interface="virtual",
        name=NAME,
        source_address=100,
        priorities={127250: 1, "attitude": 5, "status": 4},
    )
    try:
        got = []
        run(pub, rx, WallClock(), 0.0, 1.0, got, aligned_update(pub))
        hdrs = {pgn_of(m): n2k.parse_can_id(m.arbitration_id) for _, m in got}
        assert hdrs[127250].priority == 1 and hdrs[127257].priority == 5 and hdrs[127251].priority == 2
        assert hdrs[n2k.PGN_GYRO_STATUS].priority == 4 and hdrs[60928].priority == 6
        assert {h.source for h in hdrs.values()} == {100}
    finally:
        pub.close()
        rx.shutdown()


def test_bad_priority_rejected():
    with pytest.raises((ValueError, KeyError)):
        Nmea2000Publisher(channel="x", interface="virtual", name=NAME, priorities={"heading": 9})


# --- NMEA 0183 ------------------------------------------------------------------------
def read_sentences(port) -> list[list[str]]:
    raw = port.read(100000).decode("ascii")
    assert raw.endswith("\r\n")
    return [nmea0183.parse_sentence(s + "\r\n") for s in raw.split("\r\n")[:-1]]


def snap(heading, rate, state=DaemonState.ALIGNED):
    return Snapshot(state, heading, rate)


def judged(heading, rate, state=DaemonState.ALIGNED):
    """The snapshot and the daemon rule's verdict on it (sigma unknown)."""
    return snap(heading, rate, state), RULE.judge(state, heading, None)


def test_nmea0183_writer_loop():
    w = Nmea0183Writer("loop://", baudrate=38400, rate_hz=5.0)
    t = 0.0
    for k in range(200):  # 2 s at 10 ms
        t = k * 0.01
        w.update(*judged(math.radians(123.46), math.radians(1.0) / 60.0))
        w.poll(t)
    sentences = read_sentences(w.port)
    kinds = [s[0] for s in sentences]
    assert kinds.count("HETHS") == 10 and kinds.count("HEHDT") == 10 and kinds.count("HEROT") == 10
    assert sentences[0] == ["HETHS", "123.5", "A"] and sentences[1] == ["HEHDT", "123.5", "T"]
    assert ["HEROT", "1.0", "A"] in sentences
    w.close()


def test_nmea0183_not_aligned_is_invalid():
    w = Nmea0183Writer("loop://", rate_hz=1.0)
    w.update(*judged(1.0, 0.001, DaemonState.ALIGNING))
    w.poll(0.0)
    sentences = read_sentences(w.port)
    assert sentences[0] == ["HETHS", "", "V"] and sentences[1] == ["HEHDT", "", "T"]
    assert sentences[2][0] == "HEROT" and sentences[2][2] == "A"  # rate is still valid


def test_nmea0183_mode_is_the_verdict():
    w = Nmea0183Writer("loop://", rate_hz=1.0)
    modes = []
    for k, integrity in enumerate(
        [Integrity(Verdict.VALID), Integrity(Verdict.ESTIMATED, "aiding lost"), INVALID]
    ):
        w.update(snap(0.5, None), integrity)
        w.poll(float(k))
        modes.append(read_sentences(w.port)[0])
    assert modes == [["HETHS", "28.6", "A"], ["HETHS", "28.6", "E"], ["HETHS", "", "V"]]
    w.update(snap(None, None), Integrity(Verdict.VALID))  # no heading: V whatever the verdict says
    w.poll(3.0)
    assert read_sentences(w.port)[0] == ["HETHS", "", "V"]


class _BrokenPort:
    def write(self, data):
        raise serial.SerialTimeoutException("Write timeout")

    def close(self):
        pass


def test_nmea0183_write_errors_tolerated(caplog):
    w = Nmea0183Writer("loop://", rate_hz=10.0, serial_factory=lambda *a, **k: _BrokenPort())
    with caplog.at_level(logging.WARNING, logger="gyroservice.output.publisher"):
        for k in range(10):
            w.update(*judged(1.0, 0.0))
            assert w.poll(k * 0.1) == 0
    assert w.write_errors.count == 10 and w.in_failure
    assert len([r for r in caplog.records if "failed" in r.getMessage()]) == 1
    w._serial_factory = serial.serial_for_url
    assert w.reopen()
    w.update(*judged(1.0, 0.0))
    assert w.poll(2.0) > 0 and not w.in_failure
