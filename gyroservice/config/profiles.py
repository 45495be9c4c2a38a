"""IMU sensor profiles (``<name>.toml``; built-ins in ``gyroservice/data/sensors``, linked as
``config/sensors`` in the checkout): the error budget of one IMU model, units in the field
names, SI properties for the alignment engine; lookup, load and save."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import ConfigError
from ..sensor_profile import SensorProfile
from ._base import (
    _format,
    _problems,
    _read_toml,
)


#: Profiles installed for the whole machine; they override the built-ins of the same name.
SYSTEM_PROFILE_DIR = Path("/etc/gyroservice/sensors")


def sensor_profile_dir() -> Path:
    """The built-in profiles shipped in the package (``gyroservice/data/sensors``)."""
    from ..resources import data_path

    return data_path("sensors")


def sensor_profile_dirs(base_dir: Path | None = None) -> list[Path]:
    """Where a bare profile name is looked up, first match wins:

    1. ``<base_dir>/sensors`` (``base_dir`` = the directory of the config file),
    2. :data:`SYSTEM_PROFILE_DIR` (``/etc/gyroservice/sensors``),
    3. the built-ins in the package (:func:`sensor_profile_dir`).

    Duplicates (a config file in ``/etc/gyroservice``) are listed once."""
    dirs: list[Path] = []
    if base_dir is not None:
        dirs.append(Path(base_dir) / "sensors")
    dirs += [SYSTEM_PROFILE_DIR, sensor_profile_dir()]
    out: list[Path] = []
    for d in dirs:
        if not any(_same_dir(d, o) for o in out):
            out.append(d)
    return out


def _same_dir(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return a == b


def _looks_like_path(s: str) -> bool:
    return os.sep in s or "/" in s or s.endswith(".toml")


def _find_sensor_profile(name_or_path: str | os.PathLike[str], base_dir: Path | None = None) -> Path:
    """A path (relative to ``base_dir``) or a bare name looked up in
    :func:`sensor_profile_dirs` (beside the config, ``/etc/gyroservice/sensors``, built-ins)."""
    s = os.fspath(name_or_path)
    if _looks_like_path(s):
        p = Path(s).expanduser()
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        if not p.is_file():
            raise ConfigError(f"{p}: no such sensor profile file", [("", "no such file")], p)
        return p.resolve()
    if not s or not all(c.isalnum() or c in "-_." for c in s):
        raise ConfigError(f"{s!r} is not a sensor profile name or path")
    dirs = sensor_profile_dirs(base_dir)
    for d in dirs:
        cand = d / f"{s}.toml"
        if cand.is_file():
            return cand.resolve()
    known = sorted({p.stem for d in dirs if d.is_dir() for p in d.glob("*.toml")})
    raise ConfigError(
        f"no sensor profile named {s!r} (looked in {', '.join(str(d) for d in dirs)}; "
        f"known: {', '.join(known) or 'none'})"
    )


def load_sensor_profile(name_or_path: str | os.PathLike[str]) -> SensorProfile:
    """Load a profile by bare name (``"fog100"``: ``/etc/gyroservice/sensors``, then the
    built-ins) or by path."""
    path = _find_sensor_profile(name_or_path)
    data = _read_toml(path)
    try:
        return SensorProfile.model_validate(data)
    except ValidationError as e:
        probs = _problems(e, SensorProfile)
        raise ConfigError(_format(path, probs), probs, path) from None


_PROFILE_UNITS = {
    "rate_hz": "Hz",
    "gyro_bias_sigma_dph": "deg/h, 1 sigma turn-on bias",
    "gyro_arw_dpsh": "deg/sqrt(h), angle random walk",
    "gyro_bias_instability_dph": "deg/h, Allan-deviation floor",
    "accel_bias_sigma_ug": "micro-g, 1 sigma turn-on bias",
    "accel_vrw_mpsph": "m/s/sqrt(h), velocity random walk",
    "accel_bias_instability_ug": "micro-g, Allan-deviation floor",
    "gyro_scale_factor_sigma_ppm": "ppm",
    "gyro_misalignment_sigma_arcsec": "arcsec",
    "accel_scale_factor_sigma_ppm": "ppm",
    "accel_misalignment_sigma_arcsec": "arcsec",
}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite float {v}")
        r = repr(v)
        return r if any(c in r for c in ".eE") else r + ".0"
    if isinstance(v, str):
        return _toml_string(v)
    raise TypeError(f"cannot write {type(v).__name__} to a sensor profile")


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_string(s: str) -> str:
    """A TOML basic string: control characters (and DEL) escaped, the rest verbatim."""
    out = []
    for ch in s:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        elif 0xD800 <= ord(ch) <= 0xDFFF:
            raise ValueError("cannot write a lone surrogate to TOML")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def save_sensor_profile(profile: SensorProfile, path: str | os.PathLike[str]) -> Path:
    """Write ``profile`` as TOML (the format :func:`load_sensor_profile` reads), atomically."""
    p = Path(path).expanduser()
    lines = [
        "# gyroservice sensor profile (written by save_sensor_profile).",
        "# Units are in the key names: dph = deg/h, dpsh = deg/sqrt(h), ug = micro-g,",
        "# mpsph = m/s/sqrt(h).",
    ]
    for key, val in profile.model_dump().items():
        if val is None:
            continue
        unit = _PROFILE_UNITS.get(key)
        lines.append(f"{key} = {_toml_value(val)}" + (f"  # {unit}" if unit else ""))
    text = "\n".join(lines) + "\n"
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p
