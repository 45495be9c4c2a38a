"""python-can's ``socketcan`` interface on a real Linux vcan0 (kernel CAN stack, not a mock).

Besides plain send/receive, these tests pin down what python-can 4.x does when the interface
is taken down and up while buses are open, so the daemon can rely on it. Observed on Debian's
6.1 kernel (in the QEMU VM of scripts/vm/run-vcan-tests.sh), python-can 4.6.1:

* ``ip link set vcan0 down`` queues a one-shot ENETDOWN error on *every* CAN_RAW socket bound to
  vcan0. A reader blocked in ``bus.recv(timeout)`` wakes at once with
  ``can.CanOperationError`` (``error_code == errno.ENETDOWN`` == 100, "Network is down").
  After that one error, ``recv`` while the link stays down just waits out its timeout and
  returns None (reads stall; no further errors). Frames queued before the down are not lost:
  the error comes first, then the frames.
* ``bus.send`` while down raises ``can.CanOperationError`` ENETDOWN immediately, with or
  without a send timeout (no waiting for the link). Opening a new Bus while down succeeds;
  its sends fail the same way, and binding while down also queues the one-shot ENETDOWN.
* ``ip link set vcan0 up``: the *same* Bus objects work again; no reopen is needed. But a
  socket that did not call send/recv while the link was down still holds the pending ENETDOWN,
  so its first ``send`` (frame NOT transmitted) or first ``recv`` after the up raises
  ENETDOWN once, then it works (same for a Bus opened while the link was down). A daemon must treat ENETDOWN
  as transient: retry the send,
  keep reading.
* ``can.Notifier``: if a listener implements ``on_error``, the error is handed to it and the
  reader thread keeps running through a down/up; without ``on_error`` the Notifier's thread
  dies on the first ENETDOWN (``notifier.exception`` is set) and receives nothing more.
* Frames sent from another local socket arrive with ``is_rx == False`` (the kernel flags local
  loopback with MSG_DONTROUTE, which python-can maps to "transmitted by this host"); on vcan
  all traffic is local, so do not filter received frames on ``is_rx``.
"""

from __future__ import annotations

import errno
import struct
import threading
import time

import can
import pytest

pytestmark = pytest.mark.vcan

# Generous: python runs ~13x slower in the TCG VM, more so when the host is busy. Frames are
# always queued before recv is called, so a passing test never waits for these.
RECV_TIMEOUT = 5.0


def ext(arbitration_id: int, data: bytes | list[int] = b"") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=True, data=data)


def assert_enetdown(excinfo: pytest.ExceptionInfo[can.CanOperationError]) -> None:
    assert excinfo.value.error_code == errno.ENETDOWN, excinfo.value
    assert "Network is down" in str(excinfo.value)


# --- NMEA 2000 framing (ISO 11783 / J1939 29-bit identifier) -------------------------------


def n2k_can_id(priority: int, pgn: int, source: int, destination: int = 0xFF) -> int:
    """29-bit CAN ID: priority(3) | reserved+data page+PF(10) | PS(8) | source address(8)."""
    pf = (pgn >> 8) & 0xFF
    if pf < 240:  # PDU1: PS is the destination address, the PGN's low byte is 0
        pgn = (pgn & 0x3FF00) | destination
    return (priority & 0x7) << 26 | (pgn & 0x3FFFF) << 8 | (source & 0xFF)


def n2k_split_id(can_id: int) -> tuple[int, int, int, int]:
    """(priority, pgn, source, destination) of a 29-bit NMEA 2000 CAN ID."""
    priority = (can_id >> 26) & 0x7
    pgn = (can_id >> 8) & 0x3FFFF
    source = can_id & 0xFF
    destination = 0xFF
    if ((pgn >> 8) & 0xFF) < 240:
        destination = pgn & 0xFF
        pgn &= 0x3FF00
    return priority, pgn, source, destination


PGN_VESSEL_HEADING = 127250
PGN_WIND_DATA = 130306
PGN_ISO_REQUEST = 59904  # PDU1 (addressed)


def vessel_heading_payload(sid: int, heading_rad: float, variation_rad: float) -> bytes:
    # SID u8, heading u16 (1e-4 rad), deviation i16 (0x7FFF = not available),
    # variation i16 (1e-4 rad), reference: 2 bits (0 = true), 6 reserved bits set to 1.
    return struct.pack("<BHhhB", sid, round(heading_rad * 1e4), 0x7FFF, round(variation_rad * 1e4), 0xFC)


# --- plain frames ---------------------------------------------------------------------------


def test_extended_id_frames_between_two_buses(can_bus):
    tx = can_bus()
    rx = can_bus()
    frames = [
        ext(0x00000000, b""),
        ext(0x00000001, b"\x01"),
        ext(0x12345678, bytes(range(8))),
        ext(0x1FFFFFFF, b"\xff" * 8),  # largest 29-bit ID
        ext(0x0ABCDEF0, b"\xde\xad\xbe"),
    ]
    for msg in frames:
        tx.send(msg)
    for sent in frames:
        got = rx.recv(RECV_TIMEOUT)
        assert got is not None, f"frame {sent.arbitration_id:#010x} not received"
        assert got.is_extended_id
        assert not got.is_remote_frame and not got.is_error_frame and not got.is_fd
        assert got.arbitration_id == sent.arbitration_id
        assert got.dlc == len(sent.data)
        assert bytes(got.data) == bytes(sent.data)
        assert got.channel == "vcan0"
        assert got.timestamp > 0
        assert got.is_rx is False  # local loopback (MSG_DONTROUTE), see module docstring
    assert rx.recv(0.05) is None
    # The sender does not see its own frames (receive_own_messages defaults to False).
    assert tx.recv(0.05) is None


def test_standard_and_extended_ids_are_distinct(can_bus):
    tx = can_bus()
    rx = can_bus()
    tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"s"))
    tx.send(ext(0x123, b"e"))
    a, b = rx.recv(RECV_TIMEOUT), rx.recv(RECV_TIMEOUT)
    assert (a.arbitration_id, a.is_extended_id, bytes(a.data)) == (0x123, False, b"s")
    assert (b.arbitration_id, b.is_extended_id, bytes(b.data)) == (0x123, True, b"e")


def test_receive_own_messages(can_bus):
    bus = can_bus(receive_own_messages=True)
    bus.send(ext(0x18FF0042, b"own"))
    got = bus.recv(RECV_TIMEOUT)
    assert got is not None and got.arbitration_id == 0x18FF0042 and bytes(got.data) == b"own"


def test_nmea2000_heading_frame_round_trip_with_kernel_pgn_filter(can_bus):
    source = 0x23
    heading_id = n2k_can_id(2, PGN_VESSEL_HEADING, source)
    assert heading_id == 0x09F11223
    # Kernel-side filter on the PGN field only (any priority, any source).
    rx = can_bus(
        can_filters=[{"can_id": PGN_VESSEL_HEADING << 8, "can_mask": 0x3FFFF << 8, "extended": True}]
    )
    tx = can_bus()

    tx.send(ext(n2k_can_id(2, PGN_WIND_DATA, source), b"\x00" * 8))  # filtered out
    tx.send(can.Message(arbitration_id=heading_id & 0x7FF, is_extended_id=False, data=b"x"))  # 11-bit: out
    payload = vessel_heading_payload(sid=7, heading_rad=1.2345, variation_rad=-0.05)
    assert len(payload) == 8
    tx.send(ext(heading_id, payload))

    got = rx.recv(RECV_TIMEOUT)
    assert got is not None
    assert got.is_extended_id and got.arbitration_id == heading_id
    assert n2k_split_id(got.arbitration_id) == (2, PGN_VESSEL_HEADING, source, 0xFF)
    sid, heading, deviation, variation, ref = struct.unpack("<BHhhB", bytes(got.data))
    assert sid == 7
    assert heading * 1e-4 == pytest.approx(1.2345, abs=1e-4)
    assert deviation == 0x7FFF
    assert variation * 1e-4 == pytest.approx(-0.05, abs=1e-4)
    assert ref & 0x3 == 0
    assert rx.recv(0.1) is None  # wind and 11-bit frames never reached the socket


def test_nmea2000_pdu1_addressed_frame(can_bus):
    rx = can_bus()
    tx = can_bus()
    can_id = n2k_can_id(6, PGN_ISO_REQUEST, source=0x23, destination=0x42)
    assert can_id == 0x18EA4223
    # ISO request for PGN 127250, 3-byte little-endian PGN.
    tx.send(ext(can_id, PGN_VESSEL_HEADING.to_bytes(3, "little")))
    got = rx.recv(RECV_TIMEOUT)
    assert n2k_split_id(got.arbitration_id) == (6, PGN_ISO_REQUEST, 0x23, 0x42)
    assert int.from_bytes(bytes(got.data), "little") == PGN_VESSEL_HEADING


# --- link down / up -------------------------------------------------------------------------


def test_link_down_wakes_blocked_reader_with_enetdown_then_reads_stall(can_bus, vcan_link):
    rx = can_bus()
    result: dict[str, object] = {}
    started = threading.Event()

    def reader() -> None:
        started.set()
        t0 = time.monotonic()
        try:
            result["value"] = rx.recv(30.0)
        except Exception as exc:
            result["value"] = exc
        result["elapsed"] = time.monotonic() - t0

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    started.wait()
    time.sleep(0.2)
    vcan_link.down()
    th.join(35.0)
    assert not th.is_alive()
    exc = result["value"]
    assert isinstance(exc, can.CanOperationError), exc
    assert exc.error_code == errno.ENETDOWN
    assert result["elapsed"] < 20.0  # woken by the down, not by the 30 s timeout

    # The error is one-shot: while the link stays down, recv just times out.
    t0 = time.monotonic()
    assert rx.recv(0.3) is None
    assert rx.recv(0.3) is None
    assert time.monotonic() - t0 >= 0.5


def test_frames_queued_before_link_down_are_delivered_after_the_error(can_bus, vcan_link):
    tx = can_bus()
    rx = can_bus()
    witness = can_bus()
    tx.send(ext(0x101, b"q1"))
    tx.send(ext(0x102, b"q2"))
    assert [witness.recv(RECV_TIMEOUT).arbitration_id for _ in range(2)] == [0x101, 0x102]
    vcan_link.down()  # rx has not read its two frames yet
    with pytest.raises(can.CanOperationError) as excinfo:
        rx.recv(RECV_TIMEOUT)
    assert_enetdown(excinfo)
    assert [bytes(rx.recv(RECV_TIMEOUT).data) for _ in range(2)] == [b"q1", b"q2"]


def test_send_while_link_down_raises_enetdown_immediately(can_bus, vcan_link):
    tx = can_bus()
    vcan_link.down()
    assert not vcan_link.is_up()
    for timeout in (None, 10.0):
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError) as excinfo:
            tx.send(ext(0x200, b"down"), timeout=timeout)
        assert_enetdown(excinfo)
        assert time.monotonic() - t0 < 5.0  # no waiting for the link, even with a timeout
    # A Bus can be opened while the link is down; its sends fail the same way.
    late = can_bus()
    with pytest.raises(can.CanOperationError) as excinfo:
        late.send(ext(0x201))
    assert_enetdown(excinfo)


def test_same_buses_work_again_after_link_up(can_bus, vcan_link):
    tx = can_bus()
    rx = can_bus()
    vcan_link.down()
    # Consume the one-shot error on both sockets while down (as a running daemon would).
    with pytest.raises(can.CanOperationError):
        tx.send(ext(0x300))
    with pytest.raises(can.CanOperationError):
        rx.recv(RECV_TIMEOUT)
    opened_while_down = can_bus()
    vcan_link.up()

    tx.send(ext(0x301, b"again"))  # old Bus objects: no reopen needed
    got = rx.recv(RECV_TIMEOUT)
    assert got is not None and got.arbitration_id == 0x301 and bytes(got.data) == b"again"
    # A socket bound while the link was down holds the same one-shot ENETDOWN (set at bind time).
    with pytest.raises(can.CanOperationError) as excinfo:
        opened_while_down.send(ext(0x302, b"lost"))
    assert_enetdown(excinfo)
    opened_while_down.send(ext(0x302, b"late"))
    got = rx.recv(RECV_TIMEOUT)
    assert got is not None and got.arbitration_id == 0x302
    fresh = can_bus()  # and a Bus opened after the up works, of course
    fresh.send(ext(0x303))
    assert rx.recv(RECV_TIMEOUT).arbitration_id == 0x303


def test_untouched_sockets_report_a_stale_enetdown_once_after_a_bounce(can_bus, vcan_link):
    tx = can_bus()
    rx = can_bus()
    vcan_link.down()
    vcan_link.up()
    assert vcan_link.is_up()
    # Link is up again, yet the first send fails (frame NOT transmitted) ...
    with pytest.raises(can.CanOperationError) as excinfo:
        tx.send(ext(0x400, b"lost"))
    assert_enetdown(excinfo)
    tx.send(ext(0x401, b"sent"))  # ... and the retry goes through.
    # The reader likewise gets the stale error once, then the frame.
    with pytest.raises(can.CanOperationError) as excinfo:
        rx.recv(RECV_TIMEOUT)
    assert_enetdown(excinfo)
    got = rx.recv(RECV_TIMEOUT)
    assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x401, b"sent")
    assert rx.recv(0.1) is None  # 0x400 never went out


class _Recorder(can.Listener):
    """Records frame IDs; inherits Listener.on_error, which raises NotImplementedError (= unhandled)."""

    def __init__(self) -> None:
        self.ids: list[int] = []
        self.errors: list[BaseException] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.ids.append(msg.arbitration_id)


class _ErrorRecorder(_Recorder):
    def on_error(self, exc: Exception) -> None:
        self.errors.append(exc)


def _wait_for(pred, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def test_notifier_with_on_error_listener_survives_link_bounce(can_bus, vcan_link):
    rx = can_bus()
    tx = can_bus()
    rec = _ErrorRecorder()
    notifier = can.Notifier(rx, [rec], timeout=0.1)
    try:
        tx.send(ext(0x500))
        assert _wait_for(lambda: rec.ids == [0x500])
        vcan_link.down()
        assert _wait_for(lambda: len(rec.errors) == 1)
        assert isinstance(rec.errors[0], can.CanOperationError)
        assert rec.errors[0].error_code == errno.ENETDOWN
        vcan_link.up()
        with pytest.raises(can.CanOperationError):  # tx's stale error, see above
            tx.send(ext(0x501))
        tx.send(ext(0x502))
        assert _wait_for(lambda: rec.ids == [0x500, 0x502])
        assert len(rec.errors) == 1
    finally:
        notifier.stop()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_notifier_without_on_error_dies_on_link_down(can_bus, vcan_link):
    rx = can_bus()
    tx = can_bus()
    rec = _Recorder()
    notifier = can.Notifier(rx, [rec], timeout=0.1)
    try:
        vcan_link.down()
        assert _wait_for(lambda: notifier.exception is not None)
        assert isinstance(notifier.exception, can.CanOperationError)
        assert notifier.exception.error_code == errno.ENETDOWN
        vcan_link.up()
        with pytest.raises(can.CanOperationError):  # tx's stale error
            tx.send(ext(0x600))
        witness = can_bus()  # opened after the up: no stale error
        tx.send(ext(0x601))
        assert witness.recv(RECV_TIMEOUT).arbitration_id == 0x601  # the frame was delivered ...
        time.sleep(0.3)
        assert rec.ids == []  # ... but the Notifier's reader thread is gone
    finally:
        notifier.stop()
