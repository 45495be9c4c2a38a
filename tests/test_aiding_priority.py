"""The IMU has priority over the aiding: the aiding readers' work on the event loop stays
within its budget of loop time whatever arrives (AidingWork), so the loop always turns; and
the NMEA 0183 reader reads what the port has in one call, not one byte per call."""

from __future__ import annotations

import asyncio
import struct
import threading
import time
import uuid

import can
import pytest
import serial

from gyroservice.config import load_config
from gyroservice.daemon import aiding as daemon_aiding
from gyroservice.daemon.aiding import AidingReaders
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.aiding import FakePipe, aiding_config_path, until
from tests.helpers.harness import PtyLink

RMC = sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").encode()


class SlowPipe(FakePipe):
    """A pipeline whose filter update costs ``cost_s`` of CPU per record (the expensive
    measurement update the budget is there for); its data clock runs with the wall clock."""

    def __init__(self, cost_s: float) -> None:
        super().__init__(None)
        self.cost_s = cost_s
        self._t0 = time.monotonic()

    @property  # type: ignore[override]
    def last_t_s(self) -> float:
        return time.monotonic() - self._t0

    @last_t_s.setter
    def last_t_s(self, value: float | None) -> None:
        pass

    def aid(self, record) -> None:
        end = time.perf_counter() + self.cost_s
        while time.perf_counter() < end:
            pass
        self.records.append(record)


def _cog_sog(sid: int, source: int) -> can.Message:
    data = struct.pack("<BBHHH", sid & 0xFF, 0xFC, 0, 0, 0xFFFF)  # 129026: true COG 0, SOG 0
    return can.Message(arbitration_id=0x09F80200 | source, data=data, is_extended_id=True)


def _n2k_cfg(tmp_path, channel: str):
    return load_config(
        aiding_config_path(tmp_path, channel, "[aiding.nmea2000]\nenabled = true\n", n2k_enabled=True)
    )


def test_an_aiding_flood_of_expensive_records_never_holds_the_loop(tmp_path):
    """2 kHz of 129026 from 100 senders (each within the per-sender rate limit's reach: 1 kHz
    of records pass it) at 2 ms of filter work per record is twice what one core can do: the
    loop's other work (here a 5 ms ticker, as the IMU reader and the publisher are) is never
    late by more than the budget's burst and a record's cost, the aiding gets about its share
    of the loop, and what could not be worked is counted."""
    channel = f"prio-{uuid.uuid4().hex[:6]}"
    cfg = _n2k_cfg(tmp_path, channel)
    pipe = SlowPipe(0.002)
    readers = AidingReaders(cfg, lambda: pipe)
    src = readers.sources["nmea2000"]
    flood_s, rate_hz, senders = 2.0, 2000.0, 100
    late_s: list[float] = []
    sent = [0]

    def flood(stop: threading.Event) -> None:
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            t0 = time.monotonic()
            while not stop.is_set() and time.monotonic() - t0 < flood_s:
                due = int((time.monotonic() - t0) * rate_hz)
                while sent[0] < due:
                    k = sent[0]
                    bus.send(_cog_sog(k // senders, 3 + k % senders))
                    sent[0] += 1
                time.sleep(0.002)
        finally:
            bus.shutdown()

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea2000"])
        stop = threading.Event()
        th = threading.Thread(target=flood, args=(stop,), daemon=True)
        try:
            assert await until(lambda: src.connected)
            th.start()
            t_end = time.monotonic() + flood_s + 0.5
            while time.monotonic() < t_end:
                t = time.monotonic()
                await asyncio.sleep(0.005)
                late_s.append(time.monotonic() - t - 0.005)
        finally:
            stop.set()
            th.join(2.0)
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            readers.close()

    t0 = time.perf_counter()
    asyncio.run(main())
    wall_s = time.perf_counter() - t0
    assert sent[0] > 0.8 * flood_s * rate_hz  # the flood ran
    worst_s = max(late_s)
    assert worst_s < 0.15, f"the loop was held {worst_s * 1e3:.0f} ms by the aiding"
    st = readers.status()["nmea2000"]
    assert len(pipe.records) > 10  # the aiding still went on, within its share
    assert readers.work.busy_s < 2.0 * daemon_aiding.AIDING_DUTY * wall_s + 0.1
    assert st["dropped_backlog"] > 0
    assert st["frames"] + st["dropped_backlog"] + readers.work.backlog <= sent[0]


def test_aiding_within_budget_is_worked_at_once_on_the_data_clock_of_its_arrival():
    now = [0.0]
    work = daemon_aiding.AidingWork(duty=0.1, burst_s=0.01, max_backlog=3, clock=lambda: now[0])
    done: list[tuple[str, float | None]] = []

    def job(name: str, cost_s: float):
        def run(t_s):
            now[0] += cost_s
            done.append((name, t_s))

        return run

    async def main():
        work.submit("a", job("a1", 0.004), 1.0)
        work.submit("a", job("a2", 0.004), 1.1)
        assert [n for n, _ in done] == ["a1", "a2"] and work.backlog == 0  # within the burst
        work.submit("a", job("a3", 0.004), 1.2)  # 2 ms left: worked, the bucket goes below 0
        work.submit("b", job("b1", 0.001), 1.3)  # the bucket is empty: waits
        work.submit("b", job("b2", 0.001), 1.4)
        assert [n for n, _ in done] == ["a1", "a2", "a3"] and work.backlog == 2
        work.submit("b", job("b3", 0.001), 1.5)
        work.submit("a", job("a4", 0.001), 1.6)  # the backlog holds 3: the oldest (b1) goes
        assert work.backlog == 3 and work.dropped == {"b": 1}
        await asyncio.sleep(0.05)  # the fake clock stands still: no refill, nothing worked
        assert work.backlog == 3
        now[0] += 0.1  # 10 ms of budget back
        await asyncio.sleep(0.05)  # the drain's timer was set for the deficit in loop time
        while work.backlog:
            await asyncio.sleep(0.01)
        # in order, each with the data time of its arrival, not of its work
        assert done[3:] == [("b2", 1.4), ("b3", 1.5), ("a4", 1.6)]
        assert work.deferred == 4

    asyncio.run(main())
    assert done[:3] == [("a1", 1.0), ("a2", 1.1), ("a3", 1.2)]


def test_aiding_work_before_the_first_imu_sample_is_not_deferred_and_close_drops_the_backlog():
    now = [0.0]
    work = daemon_aiding.AidingWork(duty=0.5, burst_s=0.001, clock=lambda: now[0])
    done: list[float | None] = []

    def slow(t_s):
        now[0] += 1.0
        done.append(t_s)

    async def main():
        work.submit("a", slow, 2.0)
        work.submit("a", slow, 3.0)  # bucket empty: waits
        work.submit("a", slow, None)  # no data clock yet: worked at once (it only counts)
        assert done == [2.0, None] and work.backlog == 1
        work.close()
        now[0] += 100.0
        await asyncio.sleep(0.05)
        assert done == [2.0, None] and work.backlog == 0

    asyncio.run(main())


@pytest.mark.parametrize(
    ("duty", "burst_s", "backlog"), [(0.0, 0.01, 1), (1.5, 0.01, 1), (0.1, 0.0, 1), (0.1, 0.01, 0)]
)
def test_aiding_work_refuses_a_budget_that_is_none(duty, burst_s, backlog):
    with pytest.raises(ValueError, match="AidingWork"):
        daemon_aiding.AidingWork(duty=duty, burst_s=burst_s, max_backlog=backlog)


def test_read_block_takes_what_the_port_has_in_one_read(monkeypatch):
    port = serial.serial_for_url("loop://", timeout=0.1)
    try:
        data = RMC * 40  # 2.6 kB
        port.write(data)
        got = daemon_aiding.read_block(port)
        assert got == data
        assert daemon_aiding.read_block(port) == b""  # nothing more: the timeout
        monkeypatch.setattr(daemon_aiding, "SERIAL_BLOCK_BYTES", 1000)
        port.write(b"x" * 3000)  # (loop:// holds 4 kB)
        assert len(daemon_aiding.read_block(port)) == 1001  # bounded: the first byte and a block
        assert len(daemon_aiding.read_block(port)) == 1001
    finally:
        port.close()


class _CountingPort:
    """A pyserial port that counts its read calls."""

    def __init__(self, port) -> None:
        self._port = port
        self.reads = 0

    def read(self, size: int = 1) -> bytes:
        self.reads += 1
        return self._port.read(size)

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        # pyserial's own read_until calls self.read(1) per byte: the same count, whoever calls it
        return serial.Serial.read_until(self, expected, size)  # type: ignore[arg-type]

    def __getattr__(self, name: str):
        return getattr(self._port, name)


def _counted_0183_reader(tmp_path, monkeypatch, channel: str):
    """An NMEA 0183 aiding reader on a pty whose port counts its reads: (pty, ports opened,
    readers, the 0183 source)."""
    gnss = PtyLink(str(tmp_path / "gnss"))
    extra = f'[aiding.nmea0183]\nenabled = true\nurl = "{gnss.path}"\nbaudrate = 115200\n'
    cfg = load_config(aiding_config_path(tmp_path, channel, extra))
    ports: list[_CountingPort] = []
    real = serial.serial_for_url

    def counting(*args, **kwargs):
        p = _CountingPort(real(*args, **kwargs))
        ports.append(p)
        return p

    monkeypatch.setattr(serial, "serial_for_url", counting)
    pipe = FakePipe(7.0)
    readers = AidingReaders(cfg, lambda: pipe)
    return gnss, ports, readers, readers.sources["nmea0183"]


def test_nmea0183_reader_reads_in_blocks_not_bytes(tmp_path, monkeypatch):
    gnss, ports, readers, src = _counted_0183_reader(tmp_path, monkeypatch, "blk")
    n_lines = 40
    data = RMC * n_lines
    framed = [0]
    lines = src.decoder.lines

    def counted(chunk: bytes) -> list[str]:
        out = lines(chunk)
        framed[0] += len(out)
        return out

    src.decoder.lines = counted

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea0183"])
        try:
            assert await until(lambda: src.connected)
            ports[-1].reads = 0
            gnss.write(data)
            assert await until(lambda: framed[0] >= n_lines)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            gnss.close()

    asyncio.run(main())
    # 2.6 kB that the pty holds at once: a handful of reads, not one per byte
    assert ports[-1].reads <= 10, f"{ports[-1].reads} reads for {len(data)} bytes"


def test_an_idle_nmea0183_port_costs_no_reads(tmp_path, monkeypatch):
    """A device port with nothing to send is waited on by the event loop, not read with a
    timeout in an executor over and over (each empty read an executor round trip)."""
    gnss, ports, readers, src = _counted_0183_reader(tmp_path, monkeypatch, "idle")
    idle_s = 1.0

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea0183"])
        try:
            assert await until(lambda: src.connected)
            ports[-1].reads = 0
            await asyncio.sleep(idle_s)
            idle_reads = ports[-1].reads
            arrived = src.arrived
            gnss.write(RMC)  # and a sentence still comes through after the wait
            assert await until(lambda: src.arrived > arrived)
            return idle_reads
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            gnss.close()

    idle_reads = asyncio.run(main())
    # a read with the port's 0.1 s timeout would be made ~10 times in the second
    assert idle_reads <= 1, f"{idle_reads} reads of an idle port in {idle_s} s"
