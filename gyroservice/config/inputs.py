"""``[input]``: the transport, the driver and its per-driver option tables."""

from __future__ import annotations

import difflib
import typing
from typing import Annotated, Any, Literal, Optional

from pydantic import AfterValidator, ConfigDict, Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from ._base import (
    _CAN_DRIVERS,
    _STREAM_DRIVERS,
    Baudrate,
    ConfigError,
    SampleRateHz,
    _base_dir,
    _check_files,
    _Model,
    _num,
    _resolve_path,
    _resolve_url,
    _short,
    integer,
    real,
)
from ..safe_io import MIB, UnsafeFileError, read_capped
from .profiles import SensorProfile, _find_sensor_profile, load_sensor_profile


# --------------------------------------------------------------------------
# [input] and its per-driver tables
# --------------------------------------------------------------------------
class _DriverOptions(_Model):
    """Base of the validated ``[input.<driver>]`` tables. Every key is optional:
    unset keys are left to the driver's own defaults."""

    # plausibility limits: the fastest gyros measure ~35 rad/s (2000 deg/s), shock-rated
    # accelerometers ~500 g
    max_gyro_rad_s: Optional[real(1e-3, 1_000, "rad/s")] = None
    max_accel_g: Optional[real(1e-3, 1_000, "g")] = None

    def driver_dict(self) -> dict[str, Any]:
        """The dict handed to the driver: only the keys the user set."""
        return self.model_dump(exclude_unset=True)


class Kvh1750Options(_DriverOptions):
    """``[input.kvh1750]``."""

    format: Optional[Literal["A", "B"]] = None
    gyro_output: Optional[Literal["rate", "delta"]] = None
    gyro_unit: Optional[Literal["rad", "deg"]] = None
    temperature_c: Optional[integer(-100, 200, "deg C")] = None  # temperature the simulator encodes


#: contract key -> key the fog100 driver reads (both are accepted and both are passed on)
_FOG100_SYNONYMS = {"endianness": "byteorder", "gyro_lsb_rad_s": "gyro_lsb", "accel_lsb_mps2": "accel_lsb"}


class Fog100Options(_DriverOptions):
    """``[input.fog100]``."""

    sync: Optional[typing.Union[str, list[int]]] = None
    endianness: Optional[Literal["big", "little"]] = None
    byteorder: Optional[Literal["big", "little"]] = None
    value_type: Optional[Literal["int32", "float32"]] = None
    crc: Optional[Literal["crc16", "crc32"]] = None
    # one count of the frame's int32 (or the float32 scale, 1.0): 1e-12 rad/s is far
    # finer than any FOG's resolution, 1 rad/s per count far coarser than any IMU's
    gyro_lsb_rad_s: Optional[real(1e-12, 1, "rad/s")] = None
    gyro_lsb: Optional[real(1e-12, 1, "rad/s")] = None
    accel_lsb_mps2: Optional[real(1e-12, 10, "m/s^2")] = None
    accel_lsb: Optional[real(1e-12, 10, "m/s^2")] = None
    status_ok_mask: Optional[integer(0, 255)] = None  # the status byte

    @field_validator("sync")
    @classmethod
    def _sync(cls, v: str | list[int] | None) -> str | list[int] | None:
        if v is None:
            return v
        if isinstance(v, list):
            if not 1 <= len(v) <= 8 or not all(0 <= b <= 255 for b in v):
                raise ValueError(f"must be 1 to 8 byte values 0..255 (got {v!r})")
            return v
        s = v.replace("0x", "").replace("0X", "").replace(" ", "").replace(":", "")
        try:
            n = len(bytes.fromhex(s))
        except ValueError:
            n = 0
        if not 1 <= n <= 8:
            raise ValueError(f"must be a hex string of 1 to 8 whole bytes, e.g. 'A55A' or '0xA5 0x5A' (got {v!r})")
        return v

    @model_validator(mode="after")
    def _synonyms(self) -> "Fog100Options":
        for a, b in _FOG100_SYNONYMS.items():
            va, vb = getattr(self, a), getattr(self, b)
            if va is not None and vb is not None and va != vb:
                raise ValueError(f"{b}: conflicts with {a} (same setting): {vb!r} != {va!r}")
        return self

    def driver_dict(self) -> dict[str, Any]:
        d = super().driver_dict()
        for a, b in _FOG100_SYNONYMS.items():
            if a in d or b in d:
                d[a] = d[b] = d.get(a, d.get(b))
        return d


#: Largest DBC file read: a whole vehicle's DBC is a few hundred kB.
MAX_DBC_BYTES = 8 * MIB


class CanImuOptions(_DriverOptions):
    """``[input.can-imu]``."""

    dbc: Optional[str] = None
    counter_signal: Optional[str] = None
    gyro_signals: Optional[list[str]] = None
    accel_signals: Optional[list[str]] = None
    messages: Optional[list[str]] = Field(default=None, max_length=64)

    @field_validator("dbc")
    @classmethod
    def _dbc(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _resolve_path(v, info)

    @model_validator(mode="after")
    def _dbc_describes_the_imu(self, info: ValidationInfo) -> "CanImuOptions":
        """The DBC is a regular file under MAX_DBC_BYTES that cantools parses, and the
        can-imu driver finds its counter, gyro and accelerometer signals in it (the
        driver itself is built from these options, so config and driver cannot differ)."""
        if self.dbc is None or not _check_files(info):
            return self
        import cantools

        try:
            text = read_capped(self.dbc, MAX_DBC_BYTES).decode("cp1252")  # cantools' DBC encoding
            cantools.database.load_string(text, database_format="dbc")
        except UnsafeFileError as e:
            raise ValueError(f"dbc: {e}") from None
        except Exception as e:  # noqa: BLE001 - cantools raises many types on bad input
            raise ValueError(f"dbc: {self.dbc}: not a DBC file cantools can read "
                             f"({type(e).__name__}: {_short(str(e), 200)})") from None
        if "can-imu" not in _installed_driver_names():
            return self
        from ..drivers import make_driver

        try:
            make_driver("can-imu", 100.0, self.driver_dict())
        except Exception as e:  # noqa: BLE001 - any refusal of the driver names the DBC
            raise ValueError(f"dbc: {self.dbc}: does not hold the IMU messages the can-imu driver "
                             f"needs: {type(e).__name__}: {_short(str(e), 200)}") from None
        return self

    @field_validator("gyro_signals", "accel_signals")
    @classmethod
    def _three(cls, v: list[str] | None) -> list[str] | None:
        if v is not None and len(v) != 3:
            raise ValueError(f"must name 3 signals, x y z (got {len(v)})")
        return v


class CsvOptions(_DriverOptions):
    """``[input.csv]``."""


def _check_can_interface(v: str) -> str:
    try:
        from can.interfaces import VALID_INTERFACES
    except Exception:  # pragma: no cover - python-can always installed
        return v
    if VALID_INTERFACES and v not in VALID_INTERFACES:
        hint = difflib.get_close_matches(v, sorted(VALID_INTERFACES), n=1)
        extra = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(
            f"unknown python-can interface {v!r}{extra} "
            f"(known: {', '.join(sorted(VALID_INTERFACES))})"
        )
    return v


#: A python-can interface name, checked against the installed python-can's list.
CanInterface = Annotated[str, AfterValidator(_check_can_interface)]


class CanBusConfig(_Model):
    """``[input.can]``: the bus a CAN IMU is on (transport = "can")."""

    interface: CanInterface = "socketcan"
    channel: str = "can0"
    bitrate: integer(10_000, 1_000_000, "bit/s") = 500000  # classic CAN: 10 kbit/s .. 1 Mbit/s


def _installed_driver_names() -> list[str]:
    try:
        from ..drivers import available_drivers

        return sorted(available_drivers())
    except Exception:  # pragma: no cover - registry broken: no validation
        return []


#: field name -> key in the TOML ([input.can-imu] has a dash)
_DRIVER_TABLE_FIELDS = {"kvh1750": "kvh1750", "fog100": "fog100", "can_imu": "can-imu", "csv": "csv"}


class InputConfig(_Model):
    """``[input]``: where IMU data comes from and how to decode it."""

    driver: str
    transport: Literal["serial", "can", "file"] = "serial"
    url: Optional[str] = None
    baudrate: Baudrate = 921600
    rate_hz: Optional[SampleRateHz] = None  # None -> the sensor profile's rate_hz
    sensor: str = "fog100"
    reconnect_initial_s: real(0.01, 60, "s") = 0.5
    reconnect_max_s: real(0.01, 3_600, "s") = 10.0  # retry at least once an hour
    # per-driver option tables (validated, then handed to the driver as dicts)
    kvh1750: Optional[Kvh1750Options] = None
    fog100: Optional[Fog100Options] = None
    can_imu: Optional[CanImuOptions] = Field(default=None, alias="can-imu")
    csv: Optional[CsvOptions] = None
    can: CanBusConfig = Field(default_factory=CanBusConfig)
    #: tables named after other installed (third-party) drivers, unvalidated;
    #: filled by the before-validator (the alias is not meant to be written by users)
    other_driver_options: dict[str, dict[str, Any]] = Field(
        default_factory=dict, alias="__driver_tables__", exclude=True
    )

    model_config = ConfigDict(extra="forbid", populate_by_name=False)

    _profile: Optional["SensorProfile"] = PrivateAttr(default=None)

    @model_validator(mode="before")
    @classmethod
    def _collect_third_party_tables(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        known = {(f.alias or n) for n, f in cls.model_fields.items()}
        installed = set(_installed_driver_names())
        others = {}
        for key in list(data):
            if key not in known and key in installed and isinstance(data[key], dict):
                others[key] = data.pop(key)
        if others:
            data["__driver_tables__"] = others
        return data

    @field_validator("driver")
    @classmethod
    def _driver(cls, v: str) -> str:
        names = _installed_driver_names()
        if names and v not in names:
            hint = difflib.get_close_matches(v, names, n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else ""
            raise ValueError(f"unknown driver {v!r}{extra} (installed: {', '.join(names)})")
        return v

    @field_validator("sensor")
    @classmethod
    def _sensor(cls, v: str, info: ValidationInfo) -> str:
        base = _base_dir(info)
        try:
            path = _find_sensor_profile(v, base)
            load_sensor_profile(path)
        except ConfigError as e:
            raise ValueError(str(e).replace("\n", "; ")) from None
        return str(path)

    @model_validator(mode="after")
    def _cross_checks(self) -> "InputConfig":
        if self.transport in ("serial", "file") and not self.url:
            raise ValueError(f"url: required when transport = {self.transport!r}")
        if self.transport == "can" and self.driver in _STREAM_DRIVERS:
            raise ValueError(
                f"transport: driver {self.driver!r} decodes a byte stream; "
                f"transport 'can' needs a CAN driver ({', '.join(sorted(_CAN_DRIVERS))})"
            )
        if self.transport != "can" and self.driver in _CAN_DRIVERS:
            raise ValueError(f"transport: driver {self.driver!r} reads CAN frames; set transport = 'can'")
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError(
                f"reconnect_max_s: must be at least reconnect_initial_s "
                f"({_num(self.reconnect_initial_s)}) (got {_num(self.reconnect_max_s)})"
            )
        self._profile = load_sensor_profile(self.sensor)
        if self.rate_hz is None:
            self.rate_hz = self._profile.rate_hz
        return self

    @field_validator("url")
    @classmethod
    def _url(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _resolve_url(v, info)

    # --- conveniences -------------------------------------------------------
    @property
    def sensor_profile(self) -> "SensorProfile":
        if self._profile is None:
            self._profile = load_sensor_profile(self.sensor)
        return self._profile

    @property
    def driver_options(self) -> dict[str, Any]:
        """The ``[input.<driver>]`` table of the configured driver, as a plain dict.

        Only the keys the user set are present (the driver supplies defaults).
        """
        return self.options_for(self.driver)

    def options_for(self, driver: str) -> dict[str, Any]:
        for field, key in _DRIVER_TABLE_FIELDS.items():
            if key == driver:
                val = getattr(self, field)
                if val is None:
                    return {}
                return val.driver_dict()
        return dict(self.other_driver_options.get(driver, {}))


