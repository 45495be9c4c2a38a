"""Service configuration (TOML) and IMU sensor profiles.

Every table is a pydantic model with ``extra="forbid"``: a misspelt key is an
error, not a silently ignored setting. :func:`load_config` turns every problem
into one :class:`ConfigError` whose message lists each bad key by its dotted
path, one per line::

    /etc/gyroservice/gyroservice.toml: 2 problems
    site.latitude_deg: must be between -90 and 90 (got 123)
    input.kvh1750.format: must be 'A' or 'B' (got 'C')

Relative paths in a config file are resolved against the directory of that
file. See docs/guide/configuration.md for every key.

Sensor profiles (``config/sensors/<name>.toml``) describe the error budget of
one IMU model; :class:`SensorProfile` keeps the units in the field names and
offers SI properties for the alignment engine.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from pydantic import ValidationError

from ..errors import ConfigError
from ..sensor_profile import SensorProfile
from ._base import _DEG, EARTH_RATE_RAD_S, POLAR_LIMIT_DEG, STANDARD_GRAVITY, _format, _problems, _read_toml
from .inputs import InputConfig
from .profiles import load_sensor_profile, save_sensor_profile, sensor_profile_dir
from .sections import (
    AidingConfig,
    AlignmentConfig,
    Config,
    LoggingConfig,
    Nmea0183Config,
    Nmea2000Config,
    OutputConfig,
    RecorderConfig,
    SiteConfig,
    StationarityConfig,
    StatusConfig,
)

__all__ = [
    "EARTH_RATE_RAD_S",
    "POLAR_LIMIT_DEG",
    "STANDARD_GRAVITY",
    "AidingConfig",
    "AlignmentConfig",
    "Config",
    "InputConfig",
    "LoggingConfig",
    "Nmea0183Config",
    "Nmea2000Config",
    "OutputConfig",
    "RecorderConfig",
    "SensorProfile",
    "SiteConfig",
    "StationarityConfig",
    "StatusConfig",
    "check_config",
    "config_summary",
    "load_config",
    "load_sensor_profile",
    "save_sensor_profile",
    "sensor_profile_dir",
]


# --------------------------------------------------------------------------
# public: config
# --------------------------------------------------------------------------
def load_config(path: str | os.PathLike[str]) -> Config:
    """Read, validate and return the config at ``path``; raise :class:`ConfigError`."""
    p = Path(path).expanduser()
    data = _read_toml(p)
    base = p.resolve().parent
    try:
        cfg = Config.model_validate(data, context={"base_dir": base, "check_files": True})
    except ValidationError as e:
        probs = _problems(e, Config)
        raise ConfigError(_format(p, probs), probs, p) from None
    cfg._source = p.resolve()
    return cfg


#: Above this single-position heading floor (1 sigma) check-config and the daemon warn.
FLOOR_WARN_DEG = 1.0


def _expected_heading_error_deg(profile: SensorProfile, lat_deg: float) -> float:
    """Bias-limited gyrocompass azimuth error, eps_E / (Omega cos(lat)), in degrees."""
    horiz = EARTH_RATE_RAD_S * math.cos(lat_deg * _DEG)
    return math.degrees(profile.gyro_bias_sigma_rad_s / horiz)


def heading_floor_warning(cfg: Config) -> str | None:
    """A warning when a single-position method is configured for an IMU whose turn-on gyro
    bias alone puts the heading error above FLOOR_WARN_DEG at the site, else None."""
    if cfg.alignment.method == "two-position":
        return None
    floor = _expected_heading_error_deg(cfg.sensor_profile, cfg.site.latitude_deg)
    if floor <= FLOOR_WARN_DEG:
        return None
    return (
        f"single-position heading floor ~{floor:.3g} deg (1 sigma) with sensor "
        f"{cfg.sensor_profile.name!r} at {cfg.site.latitude_deg:g} deg latitude: the east gyro bias "
        f"cannot be told from a heading error in one position; alignment.method = 'two-position' "
        f"removes it (docs/design/two-position.md)"
    )


def check_config(path: str | os.PathLike[str]) -> str:
    """Validate ``path`` and return a short human summary; raise :class:`ConfigError`.
    (``gyroservice check-config`` adds the daemon's start-up checks,
    :func:`gyroservice.daemon.preflight.check_startup`.)"""
    return config_summary(load_config(path))


def config_summary(cfg: Config) -> str:
    """The short human summary of a loaded config that check-config prints."""
    s, i, a = cfg.site, cfg.input, cfg.alignment
    prof = cfg.sensor_profile
    ns = "N" if s.latitude_deg >= 0 else "S"
    ew = "E" if s.longitude_deg >= 0 else "W"
    if i.transport == "can":
        src = f"CAN {i.can.interface}:{i.can.channel} @ {i.can.bitrate} bit/s"
    elif i.transport == "serial":
        src = f"serial {i.url} @ {i.baudrate} baud"
    else:
        src = f"file {i.url}"
    opts = i.driver_options
    lines = [
        f"{cfg.source_path}: OK",
        f"site:         {abs(s.latitude_deg):.6f} {ns}, {abs(s.longitude_deg):.6f} {ew}, {s.height_m:g} m",
        f"input:        {i.driver} over {src}, {i.rate_hz:g} Hz"
        + (f", options {json.dumps(opts, sort_keys=True, allow_nan=False)}" if opts else ""),
        f"sensor:       {prof.name} ({i.sensor}); gyro bias {prof.gyro_bias_sigma_dph:g} deg/h, "
        f"ARW {prof.gyro_arw_dpsh:g} deg/sqrt(h), accel bias {prof.accel_bias_sigma_ug:g} ug",
        f"              single-position heading floor at this latitude ~ "
        f"{_expected_heading_error_deg(prof, s.latitude_deg):.3g} deg (1 sigma: gyro bias / (Earth rate cos "
        "L);"
        f" two-position alignment removes it)",
        f"alignment:    {a.method}"
        + (f" (coarse {a.coarse})" if a.method == "differential" else "")
        + f", {a.duration_s:g} s, tf {a.tf_s:g} s"
        + (
            f", realign every {a.realign_interval_s:g} s"
            if a.realign_interval_s
            else ", no periodic realignment"
        ),
        f"stationarity: rate < {cfg.stationarity.max_rate_dps:g} deg/s, vibration < "
        f"{cfg.stationarity.max_vibration_mg:g} mg over {cfg.stationarity.window_s:g} s",
    ]
    n2k = cfg.output.nmea2000
    if n2k.enabled:
        pr = n2k.priorities
        lines.append(
            f"nmea2000:     {n2k.interface}:{n2k.channel} @ {n2k.bitrate} bit/s, source address "
            f"{n2k.source_address}, "
            f"priorities heading {pr.heading} rate {pr.rate} attitude {pr.attitude}"
            + (
                f", log {n2k.log} (rotated, at most {n2k.log_max_files} x {n2k.log_max_file_mb:g} MiB)"
                if n2k.log
                else ""
            )
        )
    else:
        lines.append("nmea2000:     disabled")
    n183 = cfg.output.nmea0183
    lines.append(
        f"nmea0183:     {n183.port_summary}, {n183.rate_hz:g} Hz, talker {n183.talker}"
        if n183.enabled
        else "nmea0183:     disabled"
    )
    ai = cfg.aiding
    srcs = ([f"NMEA 2000 on {n2k.interface}:{n2k.channel}"] if ai.nmea2000.enabled else []) + (
        [f"NMEA 0183 {ai.nmea0183.url} @ {ai.nmea0183.baudrate} baud"] if ai.nmea0183.enabled else []
    )
    lines.append(
        f"aiding:       {', '.join(srcs)}; lost after {ai.lost_after_s:g} s"
        if srcs
        else "aiding:       disabled"
    )
    nv = cfg.navigation
    lines.append(
        f"navigation:   after the first alignment, through motion; degraded above "
        f"{nv.degraded_sigma_deg:g} deg (1 sigma)"
        if nv.enabled
        else "navigation:   disabled (motion withdraws the heading until a new alignment)"
    )
    lines.append(f"status:       {cfg.status.socket}")
    r = cfg.recorder
    lines.append(
        f"recorder:     {r.directory}, {r.max_files} files x {r.max_file_mb:g} MB"
        if r.enabled
        else "recorder:     disabled"
    )
    al = cfg.alignment
    lines.append(
        f"hot start:    state in {cfg.state.directory}, restored up to {al.hot_start_max_age_s:g} s old"
        if al.hot_start
        else "hot start:    disabled"
    )
    lines.append(f"logging:      {cfg.logging.level}, {cfg.logging.format}")
    warn = heading_floor_warning(cfg)
    if warn:
        lines.append(f"warning:      {warn}")
    return "\n".join(lines)
