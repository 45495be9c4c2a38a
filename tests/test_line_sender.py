"""The line outputs faster than the poll task (TSS1 at 100 Hz, NMEA 0183 over UDP / TCP at
50 Hz) are sent from one thread (gyroservice/daemon/line_sender.py): the event loop is not
woken at the line rate, the lines still go at their rate, a writer in failure is still
reopened by the poll task, a bug in a writer still ends the poll task, a stop stops the
thread."""

from __future__ import annotations

import asyncio
import contextlib
import math
import selectors
import socket
import threading
import time
from types import SimpleNamespace
from typing import Any

import pytest

from gyroservice.daemon.line_sender import LineSender
from gyroservice.daemon.outputs import POLL_PERIOD_S, Outputs
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.nmea0183_net import NetOptions, port_factory
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.output.tss1 import Tss1Options, tss1_writer
from gyroservice.snapshot import Motion, Snapshot
from gyroservice.state import DaemonState

VALID = Integrity(Verdict.VALID)
# a config with no output table of its own: the injected outputs, nothing else
NO_TABLES = SimpleNamespace(output=SimpleNamespace(plugins={}, nmea2000=None, nmea0183=None, tss1=None))


class _CountingSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
    """The event loop's selector, counting its wake-ups: the selects that wait (a timer's
    callback is followed by a select with timeout 0 for the task step it schedules)."""

    selects = 0

    def select(self, timeout: float | None = None) -> Any:
        if timeout is None or timeout > 0:
            type(self).selects += 1
        return super().select(timeout)


def _snapshot(k: int) -> Snapshot:
    motion = Motion(0.01 * k, 0.1, 0.0, 0.0, 0.2, 0.1, settled=True)
    return Snapshot(DaemonState.ALIGNED, heading_rad=1.0, roll_rad=0.02, pitch_rad=-0.01, motion=motion)


@pytest.fixture
def receiver():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    rx.setblocking(False)
    yield rx
    rx.close()


def _drain(rx: socket.socket) -> list[bytes]:
    got = []
    with contextlib.suppress(BlockingIOError):
        while True:
            got.append(rx.recv(4096))
    return got


def _run(outputs: Outputs, run_s: float, on_tick: Any = None) -> tuple[int, list[float]]:
    """The poll task for ``run_s`` on a loop whose selector counts its wake-ups; (wake-ups,
    on_tick times)."""
    ticks: list[float] = []
    _CountingSelector.selects = 0

    def tick(now_s: float) -> None:
        ticks.append(now_s)
        if on_tick is not None:
            on_tick(now_s)

    async def run() -> int:
        task = asyncio.create_task(outputs.poll_task(0.05, 0.4, tick))
        await asyncio.sleep(0.1)  # started
        before = _CountingSelector.selects
        await asyncio.sleep(run_s)
        woken = _CountingSelector.selects - before
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return woken

    loop = asyncio.SelectorEventLoop(_CountingSelector())
    try:
        return loop.run_until_complete(run()), ticks
    finally:
        loop.close()


def test_tss1_at_100_hz_goes_out_at_its_rate_without_waking_the_loop_at_it(receiver) -> None:
    """TSS1 at 100 Hz and the 0183 writer at 50 Hz over UDP under the daemon's poll task:
    the records arrive at their rates while the event loop wakes at about the poll rate
    (20 Hz), not at the line rate (before: one loop round per record)."""
    url = f"udp://127.0.0.1:{receiver.getsockname()[1]}"
    tss1 = tss1_writer(Tss1Options(enabled=True, url=url, rate_hz=100.0))
    nmea = Nmea0183Writer(url, rate_hz=50.0, serial_factory=port_factory(NetOptions()))
    outputs = Outputs({"tss1": tss1, "nmea0183": nmea})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)
    outputs.integrity = VALID
    k = 0

    def deliver(now_s: float) -> None:  # a new solution each poll period, as the reads hand it
        nonlocal k
        outputs.update(_snapshot(k))
        k += 1

    run_s = 1.5
    try:
        woken, ticks = _run(outputs, run_s, deliver)
        got = _drain(receiver)
    finally:
        outputs.close()
    records = [d for d in got if d.startswith(b":")]
    blocks = [d for d in got if d.startswith(b"$")]
    # a loaded machine: at least half the rate (the thread's schedule is drift-free)
    assert len(records) >= 0.5 * 100.0 * run_s, len(records)
    assert len(blocks) >= 0.5 * 50.0 * run_s, len(blocks)
    assert all(len(r) == 27 and r.endswith(b"\r\n") for r in records)
    assert len({r for r in records}) > 1  # the solutions handed in went out
    # the loop: the poll period's rounds, not one per record (150 at 100 Hz)
    assert woken <= 1.6 * run_s / POLL_PERIOD_S, woken
    assert len(ticks) >= 0.5 * run_s / POLL_PERIOD_S


class _Line:
    """A line output (``line_period_s``) counting its polls and the threads they came from."""

    def __init__(self, period_s: float, *, in_failure: bool = False, fails: int = 0) -> None:
        self.line_period_s = period_s
        self.next_s: float | None = None
        self.polls = 0
        self.threads: set[int] = set()
        self.in_failure = in_failure
        self.fails = fails
        self.reopened_at_s: list[float] = []
        self.closed = False
        self.raise_at: int | None = None

    def next_due_s(self) -> float | None:
        return self.next_s

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        pass

    def poll(self, now_s: float) -> int:
        self.polls += 1
        self.threads.add(threading.get_ident())
        if self.raise_at is not None and self.polls >= self.raise_at:
            raise RuntimeError("a bug in the writer")
        if self.next_s is None or now_s >= self.next_s - 1e-4:
            self.next_s = now_s + self.line_period_s
        return 1

    def reopen(self) -> bool:
        self.reopened_at_s.append(time.monotonic())
        ok = len(self.reopened_at_s) > self.fails
        self.in_failure = not ok
        return ok

    def close(self) -> None:
        self.closed = True


def test_a_fast_line_output_in_failure_is_reopened_by_the_poll_task() -> None:
    fast = _Line(0.01, in_failure=True, fails=1)
    outputs = Outputs({"tss1": fast})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)
    _run(outputs, 0.6)
    outputs.close()
    assert len(fast.reopened_at_s) == 2 and not fast.in_failure
    assert fast.reopened_at_s[1] - fast.reopened_at_s[0] >= 2 * 0.05 - 1e-3  # the backoff doubled
    assert fast.polls >= 10
    assert threading.get_ident() not in fast.threads  # polled by the line thread only


def test_a_slow_line_output_stays_on_the_poll_task() -> None:
    slow = _Line(0.1)
    outputs = Outputs({"nmea0183": slow})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)
    _run(outputs, 0.3)
    outputs.close()
    assert slow.polls >= 2 and slow.threads == {threading.get_ident()}


def test_a_bug_in_a_threaded_writer_ends_the_poll_task() -> None:
    fast = _Line(0.01)
    fast.raise_at = 5
    outputs = Outputs({"tss1": fast})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)

    async def run() -> None:
        await asyncio.wait_for(outputs.poll_task(0.05, 0.4, lambda now_s: None), 5.0)

    with pytest.raises(RuntimeError, match="a bug in the writer"):
        asyncio.run(run())
    outputs.close()


def test_cancelling_the_poll_task_or_closing_stops_the_thread() -> None:
    fast = _Line(0.01)
    outputs = Outputs({"tss1": fast})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)
    _run(outputs, 0.2)
    polls = fast.polls
    assert polls >= 5
    time.sleep(0.1)
    assert fast.polls == polls  # the task was cancelled: nothing polls any more
    assert not any(t.name == "gyroservice-lines" for t in threading.enumerate())

    sender = LineSender([fast], threading.Lock(), max_sleep_s=0.05)
    sender.start()
    time.sleep(0.05)
    sender.stop()
    polls = fast.polls
    time.sleep(0.05)
    assert fast.polls == polls and sender.error is None


def test_the_thread_polls_under_the_outputs_lock() -> None:
    """While the loop holds the lock (an update, a reopen, the alerts), the thread sends
    nothing; it goes on when the lock is released."""
    fast = _Line(0.005)
    lock = threading.Lock()
    sender = LineSender([fast], lock, max_sleep_s=0.05)
    with lock:
        sender.start()
        time.sleep(0.1)
        assert fast.polls == 0
    deadline = time.monotonic() + 5.0
    while fast.polls < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    sender.stop()
    assert fast.polls >= 3
    assert math.isfinite(fast.next_s or math.nan)


def test_0183_at_50_hz_over_tcp_a_stalled_client_is_dropped_the_others_keep_the_rate() -> None:
    """The 0183 output at 50 Hz on the TCP server, sent by the line thread: a client that
    never reads is dropped once its bounded buffer is full; the reading client gets every
    block at the rate; the event loop still wakes at about the poll rate."""
    from gyroservice.output.nmea0183_net import TcpServer

    server = TcpServer("127.0.0.1", 0, NetOptions(client_buffer_bytes=1024))
    reader = socket.create_connection(server.address)
    stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(server.address)
    reader.settimeout(0.05)
    got = bytearray()
    reading = True

    def read() -> None:
        while reading:
            with contextlib.suppress(TimeoutError):
                got.extend(reader.recv(65536))

    th = threading.Thread(target=read)
    th.start()
    writer = Nmea0183Writer("tcp://", rate_hz=50.0, serial_factory=lambda *a, **k: server)
    outputs = Outputs({"nmea0183": writer})  # type: ignore[dict-item]
    outputs.build(NO_TABLES)
    outputs.integrity = VALID
    run_s = 4.0
    try:
        woken, _ = _run(outputs, run_s, lambda now_s: outputs.update(_snapshot(0)))
        dropped, clients = server.clients_dropped, server.clients
    finally:
        reading = False
        th.join()
        outputs.close()
        reader.close()
        stalled.close()
    assert dropped == 1 and clients == 1  # the stalled one went, the reader stayed
    blocks = bytes(got).count(b"$HETHS")
    assert blocks >= 0.5 * 50.0 * run_s, blocks  # a loaded machine: at least half the rate
    lines = bytes(got).count(b"\r\n")
    assert 3 * blocks - 3 <= lines <= 3 * blocks  # THS+HDT+ROT blocks (the last maybe cut)
    assert woken <= 1.6 * run_s / POLL_PERIOD_S, woken
