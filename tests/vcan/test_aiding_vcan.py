"""The NMEA 2000 aiding reader on the kernel's CAN stack: its bus is filtered in the
kernel (can_filters: only the aiding PGNs reach the socket), a fast packet arrives
whole, and a link bounce keeps the socket (frames after the up are read again)."""

from __future__ import annotations

import asyncio
import time

import can
import pytest

from gyroservice.aiding.readers import AidingReaders
from gyroservice.analysis.demo import write_config
from gyroservice.config import load_config

pytestmark = pytest.mark.vcan

GNSS_FRAMES = ["C02B7E9A4770F82F", "C126000CD1EF4598", "C2E505007EC29403", "C3A829F6C0B67702",
               "C40000000023FC0A", "C55A00A000EEF3FF", "C6FF00FFFFFFFFFF"]  # canboat's 129029 sample


class _Pipe:
    last_t_s = 12.0

    def __init__(self):
        self.records = []

    def aid(self, record):
        self.records.append(record)


def _frame(can_id: int, hexdata: str) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes.fromhex(hexdata), is_extended_id=True)


async def _until(pred, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return pred()


def test_aiding_reader_kernel_filter_fast_packet_and_link_bounce(vcan0, can_bus, vcan_link, tmp_path):
    path = write_config(tmp_path, driver="fog100", url="/nonexistent", rate_hz=100.0, channel=vcan0, duration_s=5.0,
                        extra="[aiding.nmea2000]\nenabled = true\n")
    path.write_text(path.read_text().replace('interface = "virtual"', 'interface = "socketcan"'))
    cfg = load_config(path)
    pipe = _Pipe()
    readers = AidingReaders(cfg, lambda: pipe)
    src = readers.sources["nmea2000"]
    tx = can_bus()

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea2000"])
        try:
            assert await _until(lambda: src.connected)
            for _ in range(3):
                tx.send(_frame(0x09F11223, "012B54FF7FFF7FFC"))  # 127250: the kernel filter drops it
                tx.send(_frame(0x09F80203, "FFFCE151F600FFFF"))  # 129026
            for f in GNSS_FRAMES:
                tx.send(_frame(0x0DF80523, f))
            assert await _until(lambda: len(pipe.records) == 4), src.status()
            assert src.decoder.frames == 3 + 7  # nothing else reached the socket
            vcan_link.down()
            await asyncio.sleep(0.5)
            vcan_link.up()
            for _ in range(3):  # the sender's own stale ENETDOWN first, then frames again
                try:
                    tx.send(_frame(0x09F80203, "FFFCE151F600FFFF"))
                except can.CanOperationError:
                    continue
            assert await _until(lambda: len(pipe.records) >= 5), src.status()
            assert src.connected and src.reconnects == 0
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    asyncio.run(main())
    assert [r.source for r in pipe.records[:4]] == ["n2k:129026"] * 3 + ["n2k:129029"]
    assert all(r.t_s == 12.0 for r in pipe.records)
    assert src.decoder.rejects == {}
