"""The other config tables (``[site]``, ``[alignment]``, ``[stationarity]``, ``[output.*]``,
``[aiding]``, ``[navigation]``, ``[mounting]``, ``[status]``, ``[recorder]``, ``[state]``, ``[logging]``)
and the root :class:`Config`."""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, PrivateAttr, ValidationError, ValidationInfo, field_validator, model_validator

from ..aiding.records import DEFAULT_MAX_SPEED_KN, MAX_SPEED_CEILING_KN, MPS_PER_KNOT
from ..aligners.base import aligner_class, methods
from ..aligners.differential import DifferentialOptions as _Differential
from ..file_rotation import SizeBudget
from ..model_base import StrictModel as _Model
from ..model_base import check_files as _check_files
from ..model_base import refuse_control_chars
from ..model_base import resolve_path as _resolve_path
from ..model_base import resolve_url as _resolve_url
from ..nav.navigator import NavigatorOptions
from ..output.nmea0183_net import (
    TCP_CLIENT_BUFFER_BYTES,
    TCP_MAX_CLIENTS,
    NetUrl,
    parse_url,
    validate_port_url,
)
from ..output.registry import plugin_options
from ..ranges import Bounded, _num
from ..safe_io import UnsafeFileError, check_append_target
from ..sensor_profile import SensorProfile
from ..wire.iec61162_450 import check_source
from ..wire.nmea0183 import cycle_bits
from ..wire.nmea2000 import DEFAULT_MANUFACTURER_CODE, MANUFACTURER_CODE_MAX
from ._base import POLAR_LIMIT_DEG, Baudrate
from .inputs import CanInterface, InputConfig


# --------------------------------------------------------------------------
# [site]
# --------------------------------------------------------------------------
class SiteConfig(_Model):
    """Where the IMU is. Latitude sets the earth-rate and gravity model."""

    latitude_deg: Annotated[float, Bounded(-90, 90, "deg")]
    longitude_deg: Annotated[float, Bounded(-180, 360, "deg")] = 0.0
    #: ellipsoidal: the Challenger Deep (-10.9 km, an AUV's depth) to a stratospheric
    #: balloon; the normal-gravity model is good to far beyond both
    height_m: Annotated[float, Bounded(-12_000, 50_000, "m")] = 0.0

    @field_validator("latitude_deg")
    @classmethod
    def _lat(cls, v: float) -> float:
        # Beyond 89.5 deg the heading error is 1/cos(lat) = 115x its equator value: a
        # 0.01 deg/h navigation FOG would be off by ~4 deg, anything worse is useless.
        if abs(v) > POLAR_LIMIT_DEG:
            raise ValueError(
                f"gyrocompassing is impossible at the poles: |latitude| must be at most "
                f"{POLAR_LIMIT_DEG} deg (got {_num(v)}); the horizontal earth rate that "
                f"defines north, 15.04 deg/h * cos(latitude), vanishes there"
            )
        return v


# --------------------------------------------------------------------------
# [alignment], [stationarity]
# --------------------------------------------------------------------------
def _legacy(name: str) -> Any:
    """The type of differential's option ``name`` with its range (``Annotated``), for the
    flat legacy ``[alignment]`` key of that name."""
    f = _Differential.model_fields[name]
    return Annotated[(f.annotation, *f.metadata)] if f.metadata else f.annotation


class _AlignmentBase(_Model):
    """``[alignment]``: the method (any installed aligner, :func:`gyroservice.aligners.base.methods`),
    the duration, and per method a table ``[alignment.<method>]`` validated by that aligner's
    Options model (built below from the registry). The flat ``tf_s`` / ``coarse`` are the
    older spelling of ``[alignment.differential]`` and apply to any method with those options."""

    #: an installed method (the subclass below narrows this to the registry's names)
    method: str = "auto"
    #: one day is far beyond any gyrocompass's settling time (minutes)
    duration_s: Annotated[float, Bounded(1, 86_400, "s")] = 120.0
    #: typed by differential's Options: their ranges and defaults are written there once
    tf_s: _legacy("tf_s") = _Differential.model_fields["tf_s"].default  # type: ignore[valid-type]
    coarse: _legacy("coarse") = _Differential.model_fields["coarse"].default  # type: ignore[valid-type]
    #: up to 30 days between realignments
    realign_interval_s: Annotated[float, Bounded(10, 2_592_000, "s")] | None = None
    #: hot start (docs/guide/start.md): the last good solution in [state] directory is taken
    #: back at start if the first data shows the unit has not moved while off
    hot_start: bool = True
    #: a saved solution older than this is not restored. One day covers what the hot start is
    #: for (a power cycle, an update, a watchdog restart, a night at the quay); past it a moored
    #: hull's heading creeps with tide and loading, and the full alignment is minutes away anyway
    hot_start_max_age_s: Annotated[float, Bounded(1, 2_592_000, "s")] = 86_400.0

    _aligner_options: Any = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _tf(self) -> _AlignmentBase:
        if self.tf_s >= self.duration_s:
            raise ValueError(
                f"tf_s: must be shorter than duration_s ({_num(self.duration_s)}) (got {_num(self.tf_s)})"
            )
        cls = aligner_class(self.method)
        try:
            # the method's options, validated once by its Options model (the table already is
            # one; the flat legacy keys join it here); the aligner is built from this object
            self._aligner_options = cls.Options.model_validate(self.method_options())
            cls.check_options(self._aligner_options, self.duration_s)
        except ValueError as exc:
            raise ValueError(f"{self.method}.{exc}") from None
        return self

    def aligner_options(self) -> Any:
        """The configured method's options: an instance of its ``Options`` model, validated
        (what :func:`gyroservice.aligners.base.make_aligner` takes as ``options``); the keys
        the user set are its ``model_fields_set``."""
        if self._aligner_options is None:  # built without validation (model_construct)
            self._aligner_options = aligner_class(self.method).Options.model_validate(self.method_options())
        return self._aligner_options

    def method_options(self) -> dict[str, Any]:
        """The options of the configured method as a dict: its table, then the flat legacy
        keys it has."""
        method = self.method
        table = getattr(self, _table_field(method), None)
        opts: dict[str, Any] = table.model_dump(exclude_unset=True) if table is not None else {}
        known = aligner_class(method).Options.model_fields
        for key in ("tf_s", "coarse"):
            if key in known and key not in opts:
                opts[key] = getattr(self, key)
        return opts


def _table_field(method: str) -> str:
    return "m_" + "".join(c if c.isalnum() else "_" for c in method)


def _alignment_model() -> type[_AlignmentBase]:
    """[alignment] with ``method`` one of the installed aligners and one optional table per
    method, typed by its Options model (so errors name alignment.<method>.<key>)."""
    from pydantic import create_model

    names = tuple(methods())
    default = "auto" if "auto" in names else names[0]
    fields: dict[str, Any] = {"method": (Literal[names], default)}
    for m in names:
        opts = aligner_class(m).Options
        # a method without options has no table; the flat legacy keys (coarse: differential's
        # coarse formulation) keep their meaning over a method of that name
        if opts.model_fields and m not in _AlignmentBase.model_fields:
            fields[_table_field(m)] = (opts | None, Field(None, alias=m))
    return create_model("AlignmentConfig", __base__=_AlignmentBase, **fields)


if TYPE_CHECKING:  # a type checker sees the common fields; pydantic the registry's model
    AlignmentConfig = _AlignmentBase
else:
    AlignmentConfig = _alignment_model()


class StationarityConfig(_Model):
    #: the earth rate is 0.004 deg/s: a threshold far below it marks nothing still,
    #: one of 100 deg/s marks everything
    max_rate_dps: Annotated[float, Bounded(1e-4, 100, "deg/s")] = 0.1
    max_vibration_mg: Annotated[float, Bounded(1e-3, 1_000, "mg")] = 1.0
    #: the window's samples are held in memory: 60 s x 10 kHz x 6 float64 = 29 MB at most
    window_s: Annotated[float, Bounded(0.01, 60, "s")] = 1.0
    #: base motion (gyroservice.stationarity): the trailing horizon that tells swaying from
    #: moving; longer than the longest sway period (IMO A.424: 15 s). One record per window
    #: is kept: 3600 s / 0.01 s x 56 bytes = 20 MB at most
    sway_horizon_s: Annotated[float, Bounded(5, 3_600, "s")] = 60.0
    #: a heading change within the horizon above this is a turn (MOVING)
    max_heading_change_deg: Annotated[float, Bounded(0.1, 180, "deg")] = 3.0
    #: a tilt from the horizon's mean attitude above this is MOVING (ships roll 5-10 deg moored)
    max_tilt_excursion_deg: Annotated[float, Bounded(0.1, 90, "deg")] = 15.0
    #: horizontal acceleration (gravity removed with the gyros' attitude) above this is MOVING
    max_sway_accel_mg: Annotated[float, Bounded(0.1, 1_000, "mg")] = 5.0
    #: ... averaged over the last this many seconds (at most sway_horizon_s)
    sway_accel_average_s: Annotated[float, Bounded(1, 3_600, "s")] = 30.0
    #: the mean tests at 6 sigma of the noise of a window's means (the profile's, or learned
    #: from the data, with the data's quantum), capped by max_rate_dps / max_vibration_mg;
    #: false: those fixed limits alone (gyroservice.stationarity)
    noise_limits: bool = True

    @model_validator(mode="after")
    def _average_in_horizon(self) -> StationarityConfig:
        if self.sway_accel_average_s > self.sway_horizon_s:
            raise ValueError(
                f"sway_accel_average_s: must be at most sway_horizon_s ({_num(self.sway_horizon_s)}) "
                f"(got {_num(self.sway_accel_average_s)})"
            )
        return self

    def classifier_options(self) -> dict[str, float | bool]:
        """The keyword options of :class:`gyroservice.stationarity.StationarityMonitor`."""
        return {
            "sway_horizon_s": self.sway_horizon_s,
            "max_heading_change_deg": self.max_heading_change_deg,
            "max_tilt_excursion_deg": self.max_tilt_excursion_deg,
            "max_sway_accel_mg": self.max_sway_accel_mg,
            "sway_accel_average_s": self.sway_accel_average_s,
            "noise_limits": self.noise_limits,
        }


# --------------------------------------------------------------------------
# [output.*], [status], [recorder], [logging]
# --------------------------------------------------------------------------
class Nmea2000Priorities(_Model):
    heading: Annotated[int, Bounded(0, 7)] = 2  # the 3-bit CAN priority field
    rate: Annotated[int, Bounded(0, 7)] = 2
    attitude: Annotated[int, Bounded(0, 7)] = 3


class Nmea2000Config(_Model):
    enabled: bool = True
    interface: CanInterface = "socketcan"
    channel: str = "can0"
    bitrate: int = 250000  # exactly 250000 (checked below, with the reason)
    source_address: Annotated[int, Bounded(0, 253)] = 128  # 254 = cannot claim, 255 = global
    priorities: Nmea2000Priorities = Field(default_factory=Nmea2000Priorities)
    log: str | None = None
    #: the candump log rotates like the recorder: at most log_max_files files of
    #: log_max_file_mb (the log grows ~110 MB a day at the default rates)
    log_max_file_mb: Annotated[float, Bounded(0.01, 4_096, "MiB")] = 64.0
    log_max_files: Annotated[int, Bounded(1, 1_000)] = 4
    #: true: an existing log (or rotated file) gyroservice did not create is appended to and
    #: rotated; false: such a file is refused (only files the daemon created are touched)
    append: bool = False
    # the NAME claimed in 60928 (docs/guide/nmea2000.md): instances tell two gyros on one bus
    # apart; unique_number = None derives a stable one from /etc/machine-id. Bit widths 3, 5,
    # 4, 21, 11; manufacturer code 2047 reads as "not available"
    device_instance_lower: Annotated[int, Bounded(0, 7)] = 0
    device_instance_upper: Annotated[int, Bounded(0, 31)] = 0
    system_instance: Annotated[int, Bounded(0, 15)] = 0
    unique_number: Annotated[int, Bounded(0, 2**21 - 1)] | None = None
    manufacturer_code: Annotated[int, Bounded(0, MANUFACTURER_CODE_MAX)] = DEFAULT_MANUFACTURER_CODE
    #: PGN 127252 Heave at the reference point ([heave]; docs/guide/outputs.md)
    heave: bool = False
    #: 126983 Alert and 126985 Alert Text for the alerts (gyroservice/output/alerts_n2k.py)
    alerts: bool = False

    @field_validator("bitrate")
    @classmethod
    def _br(cls, v: int) -> int:
        if v != 250000:
            raise ValueError(f"must be 250000: NMEA 2000 runs at 250 kbit/s only (got {v})")
        return v

    @property
    def log_budget(self) -> SizeBudget:
        """The candump log's rotation budget (for the publisher's CandumpWriter)."""
        return SizeBudget.from_mb(self.log_max_file_mb, self.log_max_files)

    @field_validator("log")
    @classmethod
    def _log(cls, v: str | None, info: ValidationInfo) -> str | None:
        p = _resolve_path(v, info)
        if p is not None and _check_files(info):
            try:
                check_append_target(p)
            except UnsafeFileError as e:
                raise ValueError(str(e)) from None
        return p


#: the highest NMEA 0183 rate on a serial line (IEC 61162-1: heading at 1..20 Hz), Hz
SERIAL_MAX_RATE_HZ = 20.0

Nmea0183Sentence = Literal["THS", "HDT", "ROT", "PASHR"]
NMEA0183_DEFAULT_SENTENCES: tuple[Nmea0183Sentence, ...] = ("THS", "HDT", "ROT")


class Nmea0183Config(_Model):
    enabled: bool = False
    url: str | None = None
    baudrate: Baudrate = 4800
    # IEC 61162-1 carries heading at 1..20 Hz on a serial line (checked below); over UDP / TCP
    # (and to a file) up to 50 Hz, the rate bridge systems read attitude at
    rate_hz: Annotated[float, Bounded(1, 50, "Hz")] = 5.0
    talker: str = "HE"
    # udp:// and tcp:// only (gyroservice/output/nmea0183_net.py)
    iec61162_450: bool = False
    source: str | None = None  # TAG block s:, None = talker + "0001"
    line_count: bool = False
    broadcast: bool = False
    multicast_ttl: Annotated[int, Bounded(0, 255, "hops")] = 1
    max_clients: Annotated[int, Bounded(1, 256, "clients")] = TCP_MAX_CLIENTS
    client_buffer_bytes: Annotated[int, Bounded(1_024, 16 * 1024 * 1024, "bytes")] = TCP_CLIENT_BUFFER_BYTES
    #: the sentences of each cycle, in this order (PASHR: attitude and heave, docs/guide/outputs.md)
    sentences: list[Nmea0183Sentence] = Field(default_factory=lambda: list(NMEA0183_DEFAULT_SENTENCES))
    # alert sentences with the heading: off, ALR, or ALF/ALC/HBT (gyroservice/output/alerts_0183.py)
    alerts: Literal["off", "alr", "alf"] = "off"

    @model_validator(mode="before")
    @classmethod
    def _one_sigma_limit(cls, data: Any) -> Any:
        if isinstance(data, dict) and "estimated_sigma_deg" in data:
            raise ValueError(
                "estimated_sigma_deg: no longer a key here: THS mode E, DEGRADED and the status "
                "share one limit, [navigation] degraded_sigma_deg; move the value there"
            )
        return data

    @field_validator("talker")
    @classmethod
    def _talker(cls, v: str) -> str:
        if len(v) != 2 or not v.isascii() or not v.isalpha() or not v.isupper():
            raise ValueError(f"must be two upper-case letters, e.g. 'HE' (got {v!r})")
        return v

    @field_validator("source")
    @classmethod
    def _source(cls, v: str | None) -> str | None:
        return None if v is None else check_source(v)

    @property
    def net(self) -> NetUrl | None:
        """The parsed ``udp://`` / ``tcp://`` / ``file:`` URL (None: a serial port)."""
        return None if self.url is None else parse_url(self.url)

    @property
    def port_summary(self) -> str:
        """The port in a few words (check-config's summary)."""
        net = self.net
        if net is None:
            return f"{self.url} @ {self.baudrate} baud"
        if net.scheme == "udp":
            framing = f", IEC 61162-450 s:{self.tag_source}" if self.iec61162_450 else ""
            return f"{net} (UDP{framing})"
        if net.scheme == "tcp":
            return f"{net} (TCP server, up to {self.max_clients} clients)"
        return str(net)

    @property
    def tag_source(self) -> str:
        """The IEC 61162-450 TAG block's ``s:``."""
        return self.source or f"{self.talker}0001"

    @model_validator(mode="after")
    def _fits_the_line(self) -> Nmea0183Config:
        if self.net is not None:
            return self  # no serial line: baudrate does not apply
        if self.rate_hz > SERIAL_MAX_RATE_HZ:
            raise ValueError(
                f"rate_hz: {self.rate_hz:g} Hz on a serial line; IEC 61162-1 carries heading at 1 to "
                f"{SERIAL_MAX_RATE_HZ:g} Hz there (up to 50 Hz over udp:// or tcp://)"
            )
        bits = cycle_bits(self.talker, sentences=tuple(self.sentences))
        if self.rate_hz * bits > self.baudrate:
            raise ValueError(
                f"rate_hz: {self.rate_hz:g} Hz of {'+'.join(self.sentences)} ({bits} bit a cycle) needs "
                f"{self.rate_hz * bits:.0f} bit/s, more than baudrate = {self.baudrate}; "
                f"use rate_hz <= {int(self.baudrate // bits)} or a faster line (38400 for IEC 61162-2)"
            )
        return self

    @field_validator("url")
    @classmethod
    def _url(cls, v: str | None, info: ValidationInfo) -> str | None:
        return None if v is None else validate_port_url(v, info)

    @model_validator(mode="after")
    def _need_url(self) -> Nmea0183Config:
        if self.enabled and not self.url:
            raise ValueError("url: required when enabled = true")
        return self


class OutputConfig(_Model):
    """``[output]``: the built-in outputs' tables, and the tables of outputs registered in
    :mod:`gyroservice.output.registry` (``plugins``, by section, each validated by its
    output's options model)."""

    nmea2000: Nmea2000Config = Field(default_factory=Nmea2000Config)
    nmea0183: Nmea0183Config = Field(default_factory=Nmea0183Config)
    plugins: dict[str, Any] = Field(default_factory=dict, exclude=True)

    @model_validator(mode="before")
    @classmethod
    def _registered_tables(cls, data: Any, info: ValidationInfo) -> Any:
        """Tables of registered outputs go to ``plugins``, validated by their model; any
        other unknown table stays and is refused as an unknown key."""
        if not isinstance(data, dict):
            return data
        if "plugins" in data:
            raise ValueError("plugins: not a key (an output's table is [output.<its section>])")
        data, plugins = dict(data), {}
        for section in [k for k in data if k not in cls.model_fields]:
            model = plugin_options(section)
            if model is None:
                continue
            table = data.pop(section)
            try:
                plugins[section] = model.model_validate(table, context=info.context)
            except ValidationError as exc:
                problems = "; ".join(
                    f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors(include_url=False)
                )
                raise ValueError(f"{section}: {problems}") from None
        data["plugins"] = plugins
        return data


# --------------------------------------------------------------------------
# [aiding] (docs/guide/aiding.md)
# --------------------------------------------------------------------------
class AidingNmea2000Config(_Model):
    """129026 / 129025 / 129029 / 128259 from the bus of ``[output.nmea2000]`` (its
    interface and channel, whether or not the output is enabled)."""

    enabled: bool = False


class AidingNmea0183Config(_Model):
    """RMC / VTG / GGA / VHW from a serial port (any pyserial URL)."""

    enabled: bool = False
    url: str | None = None
    baudrate: Baudrate = 4800

    @field_validator("url")
    @classmethod
    def _url(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _resolve_url(v, info)

    @model_validator(mode="after")
    def _need_url(self) -> AidingNmea0183Config:
        if self.enabled and not self.url:
            raise ValueError("url: required when enabled = true")
        return self


class AidingConfig(_Model):
    nmea2000: AidingNmea2000Config = Field(default_factory=AidingNmea2000Config)
    nmea0183: AidingNmea0183Config = Field(default_factory=AidingNmea0183Config)
    #: with an aiding input enabled: no record for this long (IMU data time) is "aiding
    #: lost" (THS mode E); also counted from start-up
    lost_after_s: Annotated[float, Bounded(0.1, 86_400, "s")] = 10.0
    #: the fastest SOG or speed through water an aiding input may report (a faster one is
    #: refused and counted as out_of_range_sog / out_of_range_stw): a ship's, unless set
    max_speed_kn: Annotated[float, Bounded(1, MAX_SPEED_CEILING_KN, "kn")] = DEFAULT_MAX_SPEED_KN
    #: records per second taken per kind and sender (a PGN from one source address, a
    #: talker's sentence type); more are dropped before decoding and counted (dropped_rate)
    max_rate_hz: Annotated[float, Bounded(0.1, 50.0, "Hz")] = 10.0

    @property
    def enabled(self) -> bool:
        return self.nmea2000.enabled or self.nmea0183.enabled

    @property
    def max_speed_mps(self) -> float:
        return self.max_speed_kn * MPS_PER_KNOT


# --------------------------------------------------------------------------
# [navigation] (docs/design/navigation.md)
# --------------------------------------------------------------------------
class NavigationConfig(_Model):
    """After the first alignment the heading is carried through motion by the navigator
    (gyroservice.engine.navigation); ``[navigation.filter]``: its options."""

    enabled: bool = True
    #: the one heading-integrity limit (gyroservice.integrity): a heading whose 1-sigma is
    #: above it is estimated (THS mode E, the status's ths_mode), whether it comes from an
    #: alignment or the navigator (navigation enabled or not); navigating, it is also the
    #: DEGRADED state and asks for a re-alignment. 0.5 deg: 3 sigma is IMO MSC.116's 1.5 deg
    #: dynamic limit
    degraded_sigma_deg: Annotated[float, Bounded(0.001, 180, "deg")] = 0.5
    filter: NavigatorOptions = Field(default_factory=NavigatorOptions)


# --------------------------------------------------------------------------
# [mounting] (docs/guide/mounting.md)
# --------------------------------------------------------------------------
LeverArmComponent = Annotated[float, Bounded(-500, 500, "m")]


class MountingConfig(_Model):
    """The IMU's attitude on the vessel (deg: roll, then pitch, then heading, about the
    vessel's axes; gyroservice.engine.mounting) and the lever arm from the IMU to the
    output reference point (m, vessel FRD). All zero: the outputs are the IMU's."""

    roll_deg: Annotated[float, Bounded(-180, 180, "deg")] = 0.0
    pitch_deg: Annotated[float, Bounded(-90, 90, "deg")] = 0.0
    heading_deg: Annotated[float, Bounded(-360, 360, "deg")] = 0.0
    lever_arm_m: tuple[LeverArmComponent, LeverArmComponent, LeverArmComponent] = (0.0, 0.0, 0.0)


def parse_listen(v: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (an IPv4 address, ``[IPv6 address]`` or ``localhost``; port 1-65535)
    as (host, port); ValueError saying what is wrong. No name lookup: which address another
    hostname binds is the resolver's choice, not the config's."""
    host, sep, port_s = v.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{v!r}: expected HOST:PORT, e.g. 127.0.0.1:8080 or [::1]:8080")
    want = 4
    if host.startswith("[") and host.endswith("]"):
        host, want = host[1:-1], 6
    try:
        ok = (host == "localhost" and want == 4) or ipaddress.ip_address(host).version == want
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"{v!r}: the host must be an IPv4 address, an [IPv6 address] or localhost")
    if not (port_s.isascii() and port_s.isdigit()) or not 1 <= int(port_s) <= 65535:
        raise ValueError(f"{v!r}: the port must be a number from 1 to 65535")
    return host, int(port_s)


class StatusHttpConfig(_Model):
    """The read-only status page (gyroservice.daemon.status_http); absent: off."""

    listen: str

    @field_validator("listen")
    @classmethod
    def _listen(cls, v: str) -> str:
        parse_listen(refuse_control_chars(v))
        return v

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) to bind."""
        return parse_listen(self.listen)


class HeaveConfig(_Model):
    """``[heave]``: the period band (s) of the heave filter (gyroservice.engine.heave); it
    runs when an output reads heave, or when ``enabled`` (the status only)."""

    enabled: bool = False
    period_min_s: Annotated[float, Bounded(0.5, 60, "s")] = 2.0
    period_max_s: Annotated[float, Bounded(2, 300, "s")] = 25.0

    @model_validator(mode="after")
    def _band(self) -> HeaveConfig:
        if self.period_min_s >= self.period_max_s:
            raise ValueError(
                f"period_min_s ({self.period_min_s:g}) must be below period_max_s ({self.period_max_s:g})"
            )
        return self


class StatusConfig(_Model):
    socket: str = "/run/gyroservice/status.sock"
    #: ``[status.http]``: the status page; None (the table absent): no HTTP server
    http: StatusHttpConfig | None = None

    @field_validator("socket")
    @classmethod
    def _sock(cls, v: str, info: ValidationInfo) -> str:
        p = _resolve_path(v, info)
        # sun_path is 108 bytes on Linux, including the terminating NUL
        if len(os.fsencode(p)) > 107:
            raise ValueError(f"unix socket path is longer than 107 bytes: {p}")
        return p


def _directory(v: str, info: ValidationInfo) -> str:
    """A directory key: resolved against the config's folder; something there that is not a
    directory is refused (a missing one is each key's own matter)."""
    p = _resolve_path(v, info)
    if _check_files(info) and os.path.lexists(p) and not os.path.isdir(p):
        raise ValueError(f"{p}: exists and is not a directory")
    return p


class RecorderConfig(_Model):
    enabled: bool = False
    directory: str = "/var/lib/gyroservice/recordings"
    max_file_mb: Annotated[float, Bounded(0.01, 4_096, "MiB")] = 64.0
    max_files: Annotated[int, Bounded(1, 10_000)] = 16
    #: true: recording-named files in the directory that gyroservice did not create join the
    #: rotation (and may be deleted by it); false: the daemon refuses to start beside them
    append: bool = False

    @field_validator("directory")
    @classmethod
    def _dir(cls, v: str, info: ValidationInfo) -> str:
        return _directory(v, info)


class StateConfig(_Model):
    """``[state]``: where the daemon keeps its state across restarts (the hot start's last
    good solution, gyroservice.state_file). The directory must exist (the unit's
    ``StateDirectory=`` makes it): a missing one turns the hot start off, with one line."""

    directory: str = "/var/lib/gyroservice"

    @field_validator("directory")
    @classmethod
    def _dir(cls, v: str, info: ValidationInfo) -> str:
        return _directory(v, info)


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
    aiding: AidingConfig = Field(default_factory=AidingConfig)
    navigation: NavigationConfig = Field(default_factory=NavigationConfig)
    mounting: MountingConfig = Field(default_factory=MountingConfig)
    heave: HeaveConfig = Field(default_factory=HeaveConfig)
    status: StatusConfig = Field(default_factory=StatusConfig)
    recorder: RecorderConfig = Field(default_factory=RecorderConfig)
    state: StateConfig = Field(default_factory=StateConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)

    _source: Path | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _alignment_fits_the_windows(self) -> Config:
        """The method's options against the windows the daemon will give it (its
        ``check_context``): refused here, so check-config says what the daemon would."""
        from ..aligners.base import WindowContext, aligner_class

        al, st = self.alignment, self.stationarity
        if self.input.rate_hz is None:  # no rate known (the profile's is set by then): nothing to check
            return self
        context = WindowContext(
            float(self.input.rate_hz), st.window_s, al.duration_s, st.max_rate_dps, st.max_vibration_mg
        )
        try:
            aligner_class(al.method).check_context(al.aligner_options(), context)
        except ValueError as exc:
            raise ValueError(f"alignment: [alignment.{al.method}] {exc}") from None
        return self

    @property
    def source_path(self) -> Path | None:
        """The file this config was loaded from (None if built in code)."""
        return self._source

    @property
    def sensor_profile(self) -> SensorProfile:
        return self.input.sensor_profile
