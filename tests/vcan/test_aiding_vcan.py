"""The NMEA 2000 aiding reader on the kernel's CAN stack: its bus is filtered in the
kernel (can_filters: only the aiding PGNs reach the socket), a fast packet arrives
whole, and a link bounce keeps the socket (frames after the up are read again)."""

from __future__ import annotations

import asyncio

import can
import pytest

from gyroservice.config import load_config
from gyroservice.daemon.aiding import AidingReaders
from tests.helpers.aiding import CANBOAT_GNSS_FRAMES, FakePipe, frame, until
from tests.helpers.harness import write_config

pytestmark = pytest.mark.vcan


def test_aiding_reader_kernel_filter_fast_packet_and_link_bounce(vcan0, can_bus, vcan_link, tmp_path):
    path = write_config(
        tmp_path,
        driver="fog100",
        url="/nonexistent",
        rate_hz=100.0,
        channel=vcan0,
        duration_s=5.0,
        extra="[aiding.nmea2000]\nenabled = true\n",
    )
    path.write_text(path.read_text().replace('interface = "virtual"', 'interface = "socketcan"'))
    cfg = load_config(path)
    pipe = FakePipe(12.0)
    readers = AidingReaders(cfg, lambda: pipe)
    src = readers.sources["nmea2000"]
    tx = can_bus()

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea2000"])
        try:
            assert await until(lambda: src.connected)
            for _ in range(3):
                tx.send(frame(0x09F11223, "012B54FF7FFF7FFC"))  # 127250: the kernel filter drops it
                tx.send(frame(0x09F80203, "FFFCE151F600FFFF"))  # 129026
            for f in CANBOAT_GNSS_FRAMES:
                tx.send(frame(0x0DF80523, f))
            assert await until(lambda: len(pipe.records) == 4), src.status()
            assert src.decoder.frames == 3 + 7  # nothing else reached the socket
            vcan_link.down()
            await asyncio.sleep(0.5)
            vcan_link.up()
            pipe.last_t_s = 13.0  # a second of data later: the rate limit (data-clocked) lets 129026 in again
            for _ in range(3):  # the sender's own stale ENETDOWN first, then frames again
                try:
                    tx.send(frame(0x09F80203, "FFFCE151F600FFFF"))
                except can.CanOperationError:
                    continue
            assert await until(lambda: len(pipe.records) >= 5), src.status()
            assert src.connected and src.reconnects == 0
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    asyncio.run(main())
    assert [r.source for r in pipe.records[:4]] == ["n2k:129026"] * 3 + ["n2k:129029"]
    assert all(r.t_s == 12.0 for r in pipe.records[:4])
    assert all(r.t_s == 13.0 for r in pipe.records[4:])
    assert src.decoder.rejects == {}
