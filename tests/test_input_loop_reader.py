"""The IMU's serial input read on the event loop (a tty / pty): no executor thread per read,
the read that completes a window as prompt as pyserial's sized read, the timeout, the
recorder, a hang-up and a silence as before."""

from __future__ import annotations

import asyncio
import os
import threading
import time
from typing import Any

import numpy as np
import pytest

from gyroservice.config import load_config, load_sensor_profile
from gyroservice.daemon.input import InputTask
from gyroservice.daemon.refusals import make_pipeline
from gyroservice.daemon.transports import SERIAL_READ_TIMEOUT_S, InputLost, SerialInput
from gyroservice.daemon.transports_loop import LoopSerialReader
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from tests.helpers.harness import PortAdapter, PtyLink, write_config

CHUNK_S = 0.02  # the writer's period, as a device delivering in 20 ms chunks
RATE_BYTES_PER_S = 36_000  # 1 kHz of 36-byte frames
CHUNK = bytes(range(256)) * 3  # 768 bytes: any content, the reader does not frame


class Writer:
    """Writes CHUNK[:n] into the pty every CHUNK_S (n: RATE_BYTES_PER_S x CHUNK_S), stamping
    each write (monotonic, just before it) with the total written after it."""

    def __init__(self, link: PtyLink) -> None:
        self.link = link
        self.stamps: list[tuple[float, int]] = []
        self.written = bytearray()
        self.stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        n = int(RATE_BYTES_PER_S * CHUNK_S)
        t_next = time.monotonic()
        while not self.stop.is_set():
            data = CHUNK[:n]
            self.stamps.append((time.monotonic(), len(self.written) + n))
            self.link.write(data)
            self.written += data
            t_next += CHUNK_S
            self.stop.wait(max(0.0, t_next - time.monotonic()))

    def __enter__(self) -> Writer:
        self.th.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.th.join(2.0)


class Recorder:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> None:
        self.data += data

    def close(self) -> None:
        pass


def _open(tmp_path: Any, name: str) -> tuple[PtyLink, SerialInput]:
    link = PtyLink(str(tmp_path / name))
    return link, SerialInput(link.path, 921600)


def test_a_steady_stream_is_read_with_about_one_wakeup_per_read(tmp_path):
    link, port = _open(tmp_path, "steady")
    port.recorder = rec = Recorder()
    got = bytearray()

    async def main() -> tuple[LoopSerialReader, list[float]]:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        durations = []
        with Writer(link) as w:
            for _ in range(5):  # the rate is learnt
                got.extend((await reader.read(10**6))[2])
            waits0 = reader.timer_waits + reader.fd_waits
            for _ in range(15):
                t0, t1, data = await reader.read(10**6)  # never complete: the timeout ends each
                got.extend(data)
                durations.append(t1 - t0)
            waits = reader.timer_waits + reader.fd_waits - waits0
        await asyncio.sleep(0.05)
        got.extend(port.read())  # what came after the last read
        assert bytes(got) == bytes(w.written)
        return reader, [waits / 15.0, *durations]

    try:
        _, (waits_per_read, *durations) = asyncio.run(main())
    finally:
        port.close()
        link.close()
    assert bytes(rec.data) == bytes(got), "the recorder gets every byte read, once"
    # pyserial's read(n) wakes at every chunk (5 per 0.1 s read); the loop's reader sleeps
    assert waits_per_read <= 1.5, f"{waits_per_read:.2f} waits per read"
    assert float(np.median(durations)) == pytest.approx(SERIAL_READ_TIMEOUT_S, abs=0.02)


def test_the_read_completing_a_window_returns_as_its_bytes_arrive(tmp_path):
    """``want`` bytes (those completing the next window) come back as soon as they are in,
    however the rate of the stream has let the reader sleep before."""
    link, port = _open(tmp_path, "prompt")
    lat_s: list[float] = []

    async def main() -> None:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        n_read = 0  # bytes read so far
        with Writer(link) as w:
            for _ in range(5):
                n_read += len((await reader.read(10**6))[2])
            for k in range(6):
                # windows due 20 to 70 ms ahead of what was read so far (2-4 chunks, within
                # the read's timeout)
                want = int(RATE_BYTES_PER_S * (0.02 + 0.01 * k)) + 7
                _, t1, data = await reader.read(want)
                assert len(data) == want, "a read never takes more than the bytes asked for"
                n_read += want
                t_in = next(t for t, n in w.stamps if n >= n_read)  # the write carrying the last byte
                lat_s.append(t1 - t_in)
                # the rest of the read up to the next 0.1 s
                n_read += len((await reader.read(10**6))[2])

    try:
        asyncio.run(main())
    finally:
        port.close()
        link.close()
    # the 20 ms chunk carrying the last wanted byte is read as it comes (a loaded host's
    # scheduling aside), not at the end of a timer sleep or of the 0.1 s timeout
    assert float(np.median(lat_s)) < 0.01, [round(1e3 * x, 1) for x in lat_s]
    assert max(lat_s) < 0.05, [round(1e3 * x, 1) for x in lat_s]


def test_a_silent_port_is_waited_on_without_a_timer_and_data_then_comes_at_once(tmp_path):
    link, port = _open(tmp_path, "silent")

    async def main() -> tuple[int, float, bytes]:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        task = asyncio.ensure_future(reader.read(100))
        await asyncio.sleep(0.5)
        assert not task.done()
        waits = reader.timer_waits + reader.fd_waits
        t_w = time.monotonic()
        link.write(b"x" * 100)
        _, t1, data = await asyncio.wait_for(task, 1.0)
        return waits, t1 - t_w, data

    try:
        waits, lat_s, data = asyncio.run(main())
    finally:
        port.close()
        link.close()
    assert waits == 1, "one wait for the fd in 0.5 s of silence, no timeouts"
    assert data == b"x" * 100
    assert lat_s < 0.05


def test_a_hang_up_raises_input_lost(tmp_path):
    link, port = _open(tmp_path, "hup")

    async def main() -> None:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        link.write(b"y" * 50)
        assert (await reader.read(50))[2] == b"y" * 50
        task = asyncio.ensure_future(reader.read(100))
        await asyncio.sleep(0.05)
        link.unplug()  # the master closed: the daemon's end reads EIO
        await asyncio.wait_for(task, 2.0)

    try:
        with pytest.raises(InputLost):
            asyncio.run(main())
    finally:
        port.close()
        link.close()


def test_the_reader_without_a_byte_count_returns_what_the_port_holds(tmp_path):
    link, port = _open(tmp_path, "unsized")

    async def main() -> bytes:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        link.write(b"abc")
        first = (await reader.read(None))[2]
        task = asyncio.ensure_future(reader.read(None))
        await asyncio.sleep(0.1)
        assert not task.done()
        link.write(b"defg")
        return first + (await asyncio.wait_for(task, 1.0))[2]

    try:
        assert asyncio.run(main()) == b"abcdefg"
    finally:
        port.close()
        link.close()


class Host:
    """The least an InputTask needs: a config, a pipeline, and no outputs."""

    def __init__(self, cfg: Any) -> None:
        self.cfg = cfg
        self.pipeline = make_pipeline(cfg)
        self.canbus = None

    def deliver(self) -> None:
        pass

    def publish_heading_now(self, now_s: float) -> None:
        pass

    def status_changed(self) -> None:
        pass

    def new_session(self) -> None:
        pass

    def end_of_input(self) -> None:
        pass


def test_the_daemon_reads_a_pty_imu_without_an_executor_round_trip_per_read(tmp_path):
    """A KVH 1750 at 1 kHz on a pty through the input task: the samples all reach the
    engine, and the only executor call is the port's opening (was one per 0.1 s read)."""
    link = PtyLink(str(tmp_path / "imu"))
    rate_hz, seconds = 1000.0, 1.5
    cfg = load_config(
        write_config(
            tmp_path,
            driver="kvh1750",
            url=link.path,
            rate_hz=rate_hz,
            channel=f"loopread-{os.getpid()}",
            duration_s=10.0,
            sensor="kvh1750",
            extra='[input.kvh1750]\nformat = "A"\n',
        )
    )
    host = Host(cfg)
    task_in = InputTask(host, threading.Event())
    pose = Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians((0.5, -0.8, 77.0)))
    blocks = simulate_static(
        pose, ImuErrors.from_profile(load_sensor_profile("kvh1750"), None), rate_hz, seconds, seed=3
    )

    async def main() -> int:
        loop = asyncio.get_running_loop()
        calls = [0]
        submit = loop.run_in_executor

        def counted(*args: Any) -> Any:
            calls[0] += 1
            return submit(*args)

        loop.run_in_executor = counted  # type: ignore[method-assign]
        task = asyncio.ensure_future(task_in.run())
        t_end = time.monotonic() + 5.0
        while not task_in.link.connected and time.monotonic() < t_end:
            await asyncio.sleep(0.02)
        opened = calls[0]
        th = threading.Thread(
            target=emit, args=(blocks, "kvh1750", rate_hz), kwargs={"port": PortAdapter(link), "speed": 1.0}
        )
        th.start()
        while th.is_alive():
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        task_in.close()
        return calls[0] - opened

    try:
        reads_in_executor = asyncio.run(main())
    finally:
        link.close()
    assert host.pipeline.samples_in == int(rate_hz * seconds)
    assert reads_in_executor == 0, f"{reads_in_executor} executor calls while streaming"


def test_a_pyserial_wrapper_port_is_read_through_its_own_read(tmp_path):
    """``spy://`` wraps the device port and logs what its ``read`` returns: the loop's reader
    reads through it (not the fd underneath), so the wrapper still sees every byte."""
    link = PtyLink(str(tmp_path / "spied"))
    log_path = tmp_path / "spy.txt"
    port = SerialInput(f"spy://{link.path}?file={log_path}", 921600)

    async def main() -> tuple[bool, bytes]:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        link.write(b"SPIED-BYTES")
        return reader._direct, (await reader.read(11))[2]

    try:
        direct, data = asyncio.run(main())
    finally:
        port.close()
        link.close()
    assert not direct
    assert data == b"SPIED-BYTES"
    assert "SPIED-BYTES" in log_path.read_text()


def test_a_burst_beyond_the_line_discipline_buffer_is_drained_at_once(tmp_path):
    """36 kB written at once (a lockstep feed, a backlog after a stall): a read(2) of a tty
    returns at most 4095 bytes, the rest waits in the kernel; the reader that was sleeping
    between reads of a steady stream drains it as fast as the kernel refills, not 4 kB per
    0.1 s read."""
    link, port = _open(tmp_path, "burst")

    async def main() -> tuple[float, int]:
        fd = port.fileno()
        assert fd is not None
        reader = LoopSerialReader(port, fd, asyncio.get_running_loop())
        burst = 36_000
        read = 0
        with Writer(link) as w:
            for _ in range(6):  # a steady stream: the reader sleeps on its timer
                read += len((await reader.read(10**6))[2])
            assert reader.rate_bytes_per_s() is not None
            t_w = time.monotonic()
            target = len(w.written) + burst  # the burst on top of the stream
            th = threading.Thread(target=link.write, args=(b"b" * burst,), daemon=True)
            th.start()
            while read < target and time.monotonic() - t_w < 3.0:
                read += len((await reader.read(10**6))[2])
            took_s = time.monotonic() - t_w
            th.join(1.0)
        return took_s, read - (target - burst)

    try:
        took_s, got = asyncio.run(main())
    finally:
        port.close()
        link.close()
    assert got >= 36_000
    assert took_s < 0.3, f"{took_s:.2f} s for a 36 kB burst"
