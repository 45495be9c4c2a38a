"""The other config tables (``[site]``, ``[alignment]``, ``[stationarity]``, ``[output.*]``,
``[status]``, ``[recorder]``, ``[logging]``) and the root :class:`Config`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import Field, PositiveInt, PrivateAttr, ValidationInfo, field_validator, model_validator

from ._base import POLAR_LIMIT_DEG, _between, _finite, _fmt, _Model, _positive, _resolve_path, _resolve_url
from .inputs import CanInterface, InputConfig
from .profiles import SensorProfile


# --------------------------------------------------------------------------
# [site]
# --------------------------------------------------------------------------
class SiteConfig(_Model):
    """Where the IMU is. Latitude sets the earth-rate and gravity model."""

    latitude_deg: float
    longitude_deg: float = 0.0
    height_m: float = 0.0

    @field_validator("latitude_deg")
    @classmethod
    def _lat(cls, v: float) -> float:
        _finite(v)
        _between(v, -90, 90)
        if abs(v) > POLAR_LIMIT_DEG:
            raise ValueError(
                f"gyrocompassing is impossible at the poles: |latitude| must be at most "
                f"{POLAR_LIMIT_DEG} deg (got {_fmt(v)}); the horizontal earth rate that "
                f"defines north, 15.04 deg/h * cos(latitude), vanishes there"
            )
        return v

    @field_validator("longitude_deg")
    @classmethod
    def _lon(cls, v: float) -> float:
        _finite(v)
        return _between(v, -180, 360)

    @field_validator("height_m")
    @classmethod
    def _h(cls, v: float) -> float:
        _finite(v)
        return _between(v, -1000, 20000)


# --------------------------------------------------------------------------
# [alignment], [stationarity]
# --------------------------------------------------------------------------
class AlignmentConfig(_Model):
    method: Literal["coarse", "coarse-direct", "differential", "fine", "two-position"] = "differential"
    duration_s: float = 120.0
    tf_s: float = 0.05
    coarse: Literal["triad", "direct"] = "triad"
    realign_interval_s: Optional[float] = None

    @field_validator("duration_s", "tf_s", "realign_interval_s")
    @classmethod
    def _pos(cls, v: float | None) -> float | None:
        return _positive(_finite(v))

    @model_validator(mode="after")
    def _tf(self) -> "AlignmentConfig":
        if self.tf_s >= self.duration_s:
            raise ValueError(
                f"tf_s: must be shorter than duration_s ({_fmt(self.duration_s)}) (got {_fmt(self.tf_s)})"
            )
        return self


class StationarityConfig(_Model):
    max_rate_dps: float = 0.1
    max_vibration_mg: float = 1.0
    window_s: float = 1.0

    @field_validator("max_rate_dps", "max_vibration_mg", "window_s")
    @classmethod
    def _pos(cls, v: float) -> float:
        return _positive(_finite(v))


# --------------------------------------------------------------------------
# [output.*], [status], [recorder], [logging]
# --------------------------------------------------------------------------
class Nmea2000Priorities(_Model):
    heading: int = 2
    rate: int = 2
    attitude: int = 3

    @field_validator("heading", "rate", "attitude")
    @classmethod
    def _prio(cls, v: int) -> int:
        return int(_between(v, 0, 7))


class Nmea2000Config(_Model):
    enabled: bool = True
    interface: CanInterface = "socketcan"
    channel: str = "can0"
    bitrate: int = 250000
    source_address: int = 128
    priorities: Nmea2000Priorities = Field(default_factory=Nmea2000Priorities)
    log: Optional[str] = None
    # the NAME claimed in 60928 (docs/nmea2000.md): instances tell two gyros on one bus
    # apart; unique_number = None derives a stable one from /etc/machine-id
    device_instance_lower: int = 0
    device_instance_upper: int = 0
    system_instance: int = 0
    unique_number: Optional[int] = None
    manufacturer_code: int = 999

    @field_validator("device_instance_lower", "device_instance_upper", "system_instance",
                     "unique_number", "manufacturer_code")
    @classmethod
    def _name_field(cls, v: int | None, info: ValidationInfo) -> int | None:
        # NAME bit widths 3, 5, 4, 21, 11; manufacturer code 2047 reads as "not available"
        hi = {"device_instance_lower": 7, "device_instance_upper": 31, "system_instance": 15,
              "unique_number": 2**21 - 1, "manufacturer_code": 2046}[info.field_name]
        return None if v is None else int(_between(v, 0, hi))

    @field_validator("bitrate")
    @classmethod
    def _br(cls, v: int) -> int:
        if v != 250000:
            raise ValueError(f"must be 250000: NMEA 2000 runs at 250 kbit/s only (got {v})")
        return v

    @field_validator("source_address")
    @classmethod
    def _sa(cls, v: int) -> int:
        return int(_between(v, 0, 253))

    @field_validator("log")
    @classmethod
    def _log(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _resolve_path(v, info)


class Nmea0183Config(_Model):
    enabled: bool = False
    url: Optional[str] = None
    baudrate: PositiveInt = 4800
    rate_hz: float = 5.0
    talker: str = "HE"

    @field_validator("rate_hz")
    @classmethod
    def _rate(cls, v: float) -> float:
        _finite(v)
        return _between(v, 1, 20)

    @field_validator("talker")
    @classmethod
    def _talker(cls, v: str) -> str:
        if len(v) != 2 or not v.isascii() or not v.isalpha() or not v.isupper():
            raise ValueError(f"must be two upper-case letters, e.g. 'HE' (got {v!r})")
        return v

    @model_validator(mode="after")
    def _fits_the_line(self) -> "Nmea0183Config":
        from ..output.nmea0183 import cycle_bits

        bits = cycle_bits(self.talker)
        if self.rate_hz * bits > self.baudrate:
            raise ValueError(
                f"rate_hz: {self.rate_hz:g} Hz of THS+HDT+ROT ({bits} bit a cycle) needs "
                f"{self.rate_hz * bits:.0f} bit/s, more than baudrate = {self.baudrate}; "
                f"use rate_hz <= {int(self.baudrate // bits)} or a faster line (38400 for IEC 61162-2)")
        return self

    @field_validator("url")
    @classmethod
    def _url(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _resolve_url(v, info)

    @model_validator(mode="after")
    def _need_url(self) -> "Nmea0183Config":
        if self.enabled and not self.url:
            raise ValueError("url: required when enabled = true")
        return self


class OutputConfig(_Model):
    nmea2000: Nmea2000Config = Field(default_factory=Nmea2000Config)
    nmea0183: Nmea0183Config = Field(default_factory=Nmea0183Config)


class StatusConfig(_Model):
    socket: str = "/run/gyroservice/status.sock"

    @field_validator("socket")
    @classmethod
    def _sock(cls, v: str, info: ValidationInfo) -> str:
        p = _resolve_path(v, info)
        # sun_path is 108 bytes on Linux, including the terminating NUL
        if len(os.fsencode(p)) > 107:
            raise ValueError(f"unix socket path is longer than 107 bytes: {p}")
        return p


class RecorderConfig(_Model):
    enabled: bool = False
    directory: str = "/var/lib/gyroservice/recordings"
    max_file_mb: float = 64.0
    max_files: int = 16

    @field_validator("directory")
    @classmethod
    def _dir(cls, v: str, info: ValidationInfo) -> str:
        return _resolve_path(v, info)

    @field_validator("max_file_mb")
    @classmethod
    def _mb(cls, v: float) -> float:
        return _positive(_finite(v))

    @field_validator("max_files")
    @classmethod
    def _n(cls, v: int) -> int:
        if v < 1:
            raise ValueError(f"must be 1 or more (got {v})")
        return v


class LoggingConfig(_Model):
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"] = "INFO"
    format: Literal["json", "text"] = "json"

    @field_validator("level", mode="before")
    @classmethod
    def _upper(cls, v: Any) -> Any:
        return v.upper() if isinstance(v, str) else v


class Config(_Model):
    site: SiteConfig
    input: InputConfig
    alignment: AlignmentConfig = Field(default_factory=AlignmentConfig)
    stationarity: StationarityConfig = Field(default_factory=StationarityConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)
    status: StatusConfig = Field(default_factory=StatusConfig)
    recorder: RecorderConfig = Field(default_factory=RecorderConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)

    _source: Optional[Path] = PrivateAttr(default=None)

    @property
    def source_path(self) -> Path | None:
        """The file this config was loaded from (None if built in code)."""
        return self._source

    @property
    def sensor_profile(self) -> "SensorProfile":
        return self.input.sensor_profile


