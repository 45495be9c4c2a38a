"""``[output.tss1]``: heave, roll and pitch as TSS1 records (gyroservice.wire.tss1) at
``rate_hz`` (default 10, up to 100) on a serial port, ``udp://HOST:PORT``,
``tcp://[HOST]:PORT`` (a server) or ``file:PATH``: the NMEA 0183 output's ports
(gyroservice.output.nmea0183_net), the same writer with another record.

The record goes out while the snapshot has roll and pitch and is fresh; its status flag
is ``U`` (settled) when the integrity verdict is valid and the heave filter has settled,
``u`` otherwise (the heave is sent as 0 until the filter has an attitude).
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import ValidationInfo, field_validator, model_validator

from ..integrity import Integrity, Verdict
from ..model_base import StrictModel
from ..ranges import Bounded
from ..snapshot import Snapshot
from ..wire import tss1 as wire
from .nmea0183_net import NetOptions, parse_url, port_factory, validate_port_url
from .publisher import Nmea0183Writer

BITS_PER_RECORD = 10 * wire.LENGTH  # 8N1


class Tss1Options(StrictModel):
    """``[output.tss1]``: ``url`` as the NMEA 0183 output's (a relative ``file:`` path
    from the config's folder), ``rate_hz`` 1..100."""

    enabled: bool = False
    url: str | None = None
    baudrate: Annotated[int, Bounded(300, 4_000_000, "Bd")] = 9600
    rate_hz: Annotated[float, Bounded(1, 100, "Hz")] = 10.0

    @field_validator("url")
    @classmethod
    def _url(cls, v: str | None, info: ValidationInfo) -> str | None:
        return None if v is None else validate_port_url(v, info)

    @model_validator(mode="after")
    def _fits(self) -> Tss1Options:
        if self.enabled and not self.url:
            raise ValueError("url: required when enabled = true")
        if (
            self.url is not None
            and parse_url(self.url) is None
            and self.rate_hz * BITS_PER_RECORD > self.baudrate
        ):
            raise ValueError(
                f"rate_hz: {self.rate_hz:g} Hz of TSS1 needs {self.rate_hz * BITS_PER_RECORD:.0f} bit/s, "
                f"more than baudrate = {self.baudrate}; "
                f"use rate_hz <= {int(self.baudrate // BITS_PER_RECORD)} or a faster line"
            )
        return self


class Tss1Writer(Nmea0183Writer):
    """TSS1 records at ``rate_hz`` to a port of the NMEA 0183 output's kinds."""

    def __init__(self, url: str, baudrate: int = 9600, *, rate_hz: float = 10.0, **kwargs: Any) -> None:
        super().__init__(url, baudrate, rate_hz=rate_hz, sentences=(), **kwargs)  # its own line check
        self.label = f"TSS1 port {url}"
        self._snapshot: Snapshot | None = None
        self._record: bytes | None = None

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        """The latest roll, pitch and motion of ``snapshot`` with its verdict."""
        self._gate.observe(snapshot.state, integrity)
        self._snapshot = snapshot
        self._record = None

    def record(self, now_s: float) -> bytes:
        """The record due now (b'' without a fresh roll and pitch). At rates above the
        daemon's read rate the polls between two snapshots send the same record, so it is
        encoded once per :meth:`update` and its bytes kept."""
        if not self._gate.data_ok(now_s):
            return b""
        record = self._record
        if record is None:
            record = self._record = self._encode().encode("ascii")
        return record

    def _encode(self) -> str:
        snap = self._snapshot
        if snap is None or snap.roll_rad is None or snap.pitch_rad is None:
            return ""
        m = snap.motion
        if m is None:
            return wire.tss1(0.0, snap.roll_rad, snap.pitch_rad, settled=False)
        return wire.tss1(
            m.heave_m,
            snap.roll_rad,
            snap.pitch_rad,
            accel_up_mps2=m.accel_up_mps2,
            accel_horizontal_mps2=m.accel_horizontal_mps2,
            settled=m.settled and self._gate.integrity.verdict is Verdict.VALID,
        )

    def sentences(self, now_s: float) -> str:
        """The record due now ('' without a fresh roll and pitch)."""
        return self.record(now_s).decode("ascii")

    def payload(self, now_s: float) -> bytes:
        """:meth:`record`, and the ``extra`` sentences when something set them."""
        if self.extra is None:
            return self.record(now_s)
        return self.record(now_s) + self.extra(now_s).encode("ascii")


def tss1_writer(table: Tss1Options, *, truncate_file: bool = False) -> Tss1Writer:
    """The writer of a ``[output.tss1]`` table (``truncate_file``: a ``file:`` starts empty)."""
    assert table.url is not None
    kwargs: dict[str, Any] = {}
    if parse_url(table.url) is not None:
        kwargs["serial_factory"] = port_factory(NetOptions(), truncate_file=truncate_file)
    return Tss1Writer(table.url, table.baudrate, rate_hz=table.rate_hz, **kwargs)


def build(cfg: Any, table: Tss1Options) -> Tss1Writer | None:
    """The output of an enabled table (gyroservice.output.registry registers it)."""
    return tss1_writer(table) if table.enabled else None


def build_file(cfg: Any, table: Tss1Options) -> Tss1Writer | None:
    """``build`` for ``gyroservice replay``: a ``file:`` starts empty."""
    return tss1_writer(table, truncate_file=True) if table.enabled else None


__all__ = ["Tss1Options", "Tss1Writer", "build", "build_file", "tss1_writer"]
