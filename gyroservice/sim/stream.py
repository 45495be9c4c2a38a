"""Stream simulated IMU blocks in a device's wire format: serial, CAN or a file.

``emit(blocks, fmt, rate_hz, serial_url=..., can_spec=..., out_path=..., speed=...)``
encodes each :class:`~gyroservice.samples.ImuBlock` with driver ``fmt``
(``kvh1750``, ``fog100`` or ``can-imu``) and writes it out, paced at real time
times ``speed`` (``None`` / 0 = as fast as possible). Pacing follows the data
clock (``t_s`` of the blocks, counted from the first sample), so the device's
rate is reproduced without drift. Blocks are split into chunks of at most
``chunk_s`` of data so a long block does not arrive in one burst.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, TYPE_CHECKING, Any, cast

from ..samples import ImuBlock

if TYPE_CHECKING:  # pyserial and python-can are imported for the sink they serve
    import can
    import serial

    from ..drivers import CanDriver, StreamDriver

__all__ = ["EmitStats", "emit", "parse_can_spec"]


class EmitStats(dict[str, int]):
    """Counters returned by :func:`emit`: samples, bytes (stream), frames (CAN)."""


def parse_can_spec(spec: str) -> tuple[str, str]:
    """``"virtual:imu"`` -> ("virtual", "imu"); ``"vcan0"`` -> ("socketcan", "vcan0")."""
    if ":" in spec:
        iface, chan = spec.split(":", 1)
        return iface, chan
    return "socketcan", spec


def _chunks(block: ImuBlock, n_max: int) -> Iterator[ImuBlock]:
    n = len(block)
    for k in range(0, n, n_max):
        yield block.select(slice(k, min(n, k + n_max)))


def emit(
    blocks: Iterable[ImuBlock],
    fmt: str,
    rate_hz: float,
    *,
    serial_url: str | None = None,
    can_spec: str | None = None,
    out_path: str | None = None,
    speed: float | None = None,
    options: dict[str, Any] | None = None,
    baudrate: int = 921600,
    chunk_s: float = 0.02,
    stop: threading.Event | None = None,
    port: serial.SerialBase | None = None,
    bus: can.BusABC | None = None,
) -> EmitStats:
    """Encode ``blocks`` with driver ``fmt`` and send them to exactly one sink.

    ``serial_url``: any pyserial URL (``/dev/pts/3``, ``socket://host:port``, ``loop://``);
    ``can_spec``: ``interface:channel`` for python-can; ``out_path``: a file (bytes, or
    candump -L lines for CAN formats). ``port`` / ``bus`` pass an already open pyserial
    port / python-can bus instead (not closed here). ``stop`` (threading.Event) ends the
    stream early. Returns an :class:`EmitStats`.
    """
    from ..drivers import make_driver

    sinks = [x is not None for x in (serial_url, can_spec, out_path, port, bus)]
    if sum(sinks) != 1:
        raise ValueError("emit: give exactly one of serial_url, can_spec, out_path (or port/bus)")
    drv = make_driver(fmt, rate_hz, options or {})
    is_can = drv.kind == "can"
    own: list[Callable[[], object]] = []
    write_bytes: Callable[[bytes], object] | None = None
    send_msgs: Callable[[list[can.Message]], None] | None = None
    f: IO[Any] | None = None
    if serial_url is not None or port is not None:
        if is_can:
            raise ValueError(f"format {fmt!r} is a CAN format: use can_spec")
        if port is None:
            import serial

            port = serial.serial_for_url(serial_url, baudrate=baudrate)
            own.append(port.close)
        write_bytes = port.write
    elif can_spec is not None or bus is not None:
        if not is_can:
            raise ValueError(f"format {fmt!r} is a byte-stream format: use serial_url or out_path")
        if bus is None:
            import can

            assert can_spec is not None  # exactly one sink (checked above)
            iface, chan = parse_can_spec(can_spec)
            bus = can.Bus(interface=iface, channel=chan, bitrate=500000)
            own.append(bus.shutdown)
        sink_bus = bus

        def send_to_bus(msgs: list[can.Message]) -> None:
            for m in msgs:
                sink_bus.send(m)

        send_msgs = send_to_bus
    else:
        assert out_path is not None  # exactly one sink (checked above)
        f = sink_file = open(out_path, "w" if is_can else "wb")
        own.append(f.close)
        if is_can:
            from ..wire.candump import format_line

            def send_to_file(msgs: list[can.Message]) -> None:
                for m in msgs:
                    sink_file.write(format_line(m, "can0", m.timestamp or None) + "\n")

            send_msgs = send_to_file
        else:
            write_bytes = f.write
    stats = EmitStats(samples=0, bytes=0, frames=0)
    n_chunk = max(1, int(round(chunk_s * rate_hz)))
    t_data0 = None
    t_wall0 = time.monotonic()
    try:
        for block in blocks:
            for part in _chunks(block, n_chunk):
                if stop is not None and stop.is_set():
                    return stats
                if speed:
                    if t_data0 is None:
                        t_data0 = float(part.t_s[0])
                    due = t_wall0 + (float(part.t_s[-1]) - t_data0) / speed
                    delay = due - time.monotonic()
                    if delay > 0:
                        if stop is not None:
                            if stop.wait(delay):
                                return stats
                        else:
                            time.sleep(delay)
                if is_can:  # kind "can": a CanDriver; "stream": a StreamDriver
                    msgs = cast("CanDriver", drv).encode_can(part)
                    cast("Callable[[list[can.Message]], None]", send_msgs)(msgs)
                    stats["frames"] += len(msgs)
                else:
                    data = cast("StreamDriver", drv).encode(part)
                    cast("Callable[[bytes], object]", write_bytes)(data)
                    stats["bytes"] += len(data)
                stats["samples"] += len(part)
    finally:
        for close in reversed(own):
            with contextlib.suppress(Exception):
                close()
    return stats
