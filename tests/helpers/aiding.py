"""Shared by the aiding reader tests (host and vcan): a stand-in pipeline and a poll."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

from tests.helpers.harness import write_config


class FakePipe:
    """What the aiding readers use of a Pipeline: ``last_t_s`` and ``aid``."""

    def __init__(self, last_t_s: float | None):
        self.last_t_s = last_t_s
        self.records: list = []

    def aid(self, record) -> None:
        self.records.append(record)


def aiding_config_path(tmp_path: Path, channel: str, extra: str, rate_hz: float = 100.0, **kw) -> Path:
    """A config for the aiding reader tests: a FOG100 on a device that is never opened (the
    tests drive the readers alone), no NMEA 2000 output unless ``n2k_enabled`` says so, and
    ``extra`` (the ``[aiding...]`` tables under test)."""
    kw.setdefault("n2k_enabled", False)
    return write_config(
        tmp_path,
        driver="fog100",
        url="/nonexistent",
        rate_hz=rate_hz,
        channel=channel,
        duration_s=5.0,
        extra=extra,
        **kw,
    )


async def until(pred, timeout_s: float = 10.0) -> bool:
    """Poll ``pred`` on the running loop until it holds or ``timeout_s`` passes."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return pred()


# canboatjs test/pgns/129029.js: the 7 frames of one 129029 fast packet from source 0x23
# (lat 42.4913166, lon -70.8850733, altitude 41.4 m, DGNSS fix)
CANBOAT_GNSS_ID = 0x0DF80523
CANBOAT_GNSS_FRAMES = [
    "C02B7E9A4770F82F",
    "C126000CD1EF4598",
    "C2E505007EC29403",
    "C3A829F6C0B67702",
    "C40000000023FC0A",
    "C55A00A000EEF3FF",
    "C6FF00FFFFFFFFFF",
]


def frame(can_id: int, hexdata: str):
    """An extended-id can.Message."""
    import can

    return can.Message(arbitration_id=can_id, data=bytes.fromhex(hexdata), is_extended_id=True)
