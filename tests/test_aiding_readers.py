"""The daemon's aiding reader tasks alone: the NMEA 0183 port retried while missing and
reopened after it vanished (a pty unplugged and replugged), as the IMU input is."""

from __future__ import annotations

import asyncio

from gyroservice.config import load_config
from gyroservice.daemon.aiding import AidingReaders
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.aiding import FakePipe, aiding_config_path, until
from tests.helpers.harness import PtyLink

RMC = sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").encode()


def test_nmea0183_port_missing_then_vanished_is_retried(tmp_path):
    gnss_path = str(tmp_path / "gnss")
    cfg = load_config(
        aiding_config_path(
            tmp_path,
            "rd",
            f'[aiding.nmea0183]\nenabled = true\nurl = "{gnss_path}"\n',
            n2k_enabled=False,
            reconnect_initial_s=0.05,
            reconnect_max_s=0.2,
        )
    )
    pipe = FakePipe(3.5)
    readers = AidingReaders(cfg, lambda: pipe)
    src = readers.sources["nmea0183"]
    link = None

    async def main():
        nonlocal link
        task = asyncio.create_task(readers.tasks()["aiding-nmea0183"])
        try:
            assert await until(lambda: src.error is not None)  # not there yet: retried
            assert not src.connected
            link = PtyLink(gnss_path)
            assert await until(lambda: src.connected)
            link.write(RMC)
            assert await until(lambda: len(pipe.records) == 2)
            link.unplug()
            assert await until(lambda: not src.connected)
            link.replug()
            assert await until(lambda: src.connected and src.reconnects == 1)
            link.write(RMC)
            assert await until(lambda: len(pipe.records) == 4), src.status()
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            if link is not None:
                link.close()

    asyncio.run(main())
    assert all(r.t_s == 3.5 for r in pipe.records)
    assert src.status()["received"] == {"0183:RMC": 4} and src.status()["rejected"] == {}
