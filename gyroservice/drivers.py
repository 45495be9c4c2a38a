"""The driver API: the two driver bases, their options, their counters, and the registry.

A driver turns the wire form of one IMU model into :class:`~gyroservice.samples.ImuBlock` s
(SI units: rad/s and m/s^2, body axes FRD). There are two kinds, one base each:

- :class:`StreamDriver` (``kind = "stream"``): bytes in (serial port, TCP socket, a raw
  capture), samples out. Fixed-length binary frames with a header and a CRC need no parsing
  loop of their own: :class:`gyroservice_drivers.framed.FramedStreamDriver` splits the stream
  with the central :class:`gyroservice_drivers.lexer.FrameLexer` (gpsd's packet lexer, made
  vectorised) and calls the driver's ``decode_frames`` on the frames that check.
- :class:`CanDriver` (``kind = "can"``): ``can.Message`` s in, samples out; the driver
  declares the CAN filters it needs (:meth:`CanDriver.can_filters`).

Every driver class declares ``name`` (the ``[input] driver`` value and the
``[input.<name>]`` table), ``kind`` and ``Options``: a :class:`DriverOptions` pydantic model
(``extra="forbid"``: an unknown key is refused by name). The config validates the table with
it; the driver receives the keys the user set as a dict (:meth:`DriverOptions.driver_dict`).

Drivers are found only through the entry-point group ``gyroservice.drivers``, as python-can
finds its interfaces: the built-ins register there in gyroservice's pyproject.toml, a third
party in its own (examples/driver-plugin/, docs/guide/drivers.md). The loader and its checks are
:mod:`gyroservice.plugins`, shared with the aligners: a third-party driver with a built-in's
name is ignored, with a warning naming its distribution.

Contract every driver keeps:

- ``feed`` / ``feed_can`` never raise on any input. A frame that fails a check is skipped and
  counted in ``stats.rejects[reason]``; the driver resynchronises on the next candidate
  header, so garbage costs frames, never the stream.
- Partial frames at the end of a buffer are kept for the next call: bytes may be split anywhere.
"""

from __future__ import annotations

import abc
import importlib.metadata
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, ValidationInfo

from . import plugins
from .model_base import MAX_STRING_CHARS, check_files, resolve_path
from .errors import GyroserviceError
from .ranges import Bounded, integer, real
from .samples import ImuBlock

if TYPE_CHECKING:  # python-can is imported by CAN drivers only
    import can

__all__ = [
    "ENTRY_POINT_GROUP", "Driver", "StreamDriver", "CanDriver", "DriverOptions", "DriverStats",
    "DriverInfo", "DriverLoadError", "UnknownDriver", "available_drivers", "load_driver",
    "make_driver", "installed_drivers", "ignored_drivers", "Bounded", "real", "integer", "config_path",
    "checking_files",
]

ENTRY_POINT_GROUP = "gyroservice.drivers"
DriverKind = Literal["stream", "can"]


# ---------------------------------------------------------------------------- options
class DriverOptions(BaseModel):
    """Base of every driver's ``Options``: the ``[input.<name>]`` table.

    Subclass it and declare each option as an optional field (``None`` = the driver's own
    default), with a unit in the name and a range: ``Annotated[float, Bounded(lo, hi, unit)]``
    (``Annotated[int, ...]`` for an integer; ``real(lo, hi, unit)`` and ``integer(lo, hi)``
    build the same types, but a call is not a type to a type checker; the docs' table of
    ranges is generated from them). Unknown keys,
    NaN and infinity are refused. Validators may raise ``ValueError("key: message")`` to
    name the key. The two plausibility limits below are common to all drivers.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_max_length=MAX_STRING_CHARS)

    # the fastest gyros measure ~35 rad/s (2000 deg/s), shock-rated accelerometers ~500 g
    max_gyro_rad_s: Annotated[float, Bounded(1e-3, 1_000, "rad/s")] | None = None
    max_accel_g: Annotated[float, Bounded(1e-3, 1_000, "g")] | None = None

    def driver_dict(self) -> dict[str, Any]:
        """The dict handed to the driver: only the keys the user set."""
        return self.model_dump(exclude_unset=True)


def config_path(value: str | None, info: ValidationInfo) -> str | None:
    """For an option that names a file: a relative path made absolute against the config
    file's folder (use it in a ``field_validator``)."""
    return resolve_path(value, info)


def checking_files(info: ValidationInfo) -> bool:
    """True when a config file is being validated (``check-config``, daemon start), when a
    validator may open the files the options name; False for models built in code."""
    return check_files(info)


# ---------------------------------------------------------------------------- counters
@dataclass
class DriverStats:
    """Counters a driver keeps; the daemon publishes them in its status.

    ``frames_ok``: frames that became samples. ``rejects[reason]``: frames dropped, one reason
    each (``crc``, ``out_of_range``, ...). ``bytes_skipped``: bytes dropped while hunting a
    header. ``gaps``: samples missing according to the sequence counter. ``flags[event]``:
    counted events that drop nothing (``status_invalid``: a sample emitted with
    ``valid=False``; ``internal_error``: a bug caught by the never-raise guard).
    """

    frames_ok: int = 0
    rejects: Counter[str] = field(default_factory=Counter)
    bytes_skipped: int = 0
    gaps: int = 0
    flags: Counter[str] = field(default_factory=Counter)

    @property
    def frames_rejected(self) -> int:
        return sum(self.rejects.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames_ok": self.frames_ok,
            "frames_rejected": self.frames_rejected,
            "rejects": dict(self.rejects),
            "bytes_skipped": self.bytes_skipped,
            "gaps": self.gaps,
            "flags": dict(self.flags),
        }


# ---------------------------------------------------------------------------- the bases
class Driver(abc.ABC):
    """What every driver is: ``name``, ``kind``, ``Options``, ``stats`` and :meth:`reset`.

    Subclass :class:`StreamDriver` or :class:`CanDriver`, not this. ``rate_hz`` is the
    nominal output rate of the unit; ``options`` the ``[input.<name>]`` keys the user set.
    """

    #: The entry-point name, ``[input] driver`` value and ``[input.<name>]`` table.
    name: ClassVar[str] = ""
    kind: ClassVar[DriverKind]
    #: The options model; the config validates ``[input.<name>]`` with it.
    Options: ClassVar[type[DriverOptions]] = DriverOptions

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        self.rate_hz = float(rate_hz)
        self.options: dict[str, Any] = dict(options or {})
        self.stats = DriverStats()

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget partial frames and counter history, keep ``stats`` (the input was lost)."""


class StreamDriver(Driver):
    """Bytes in, samples out. Implement :meth:`feed` and :meth:`reset`; :meth:`encode`
    (for the simulator and tests) and :meth:`bytes_wanted` are optional hooks."""

    kind: ClassVar[DriverKind] = "stream"

    @abc.abstractmethod
    def feed(self, data: bytes) -> ImuBlock:
        """Consume ``data``; return the samples completed so far. Never raises."""

    def encode(self, block: ImuBlock) -> bytes:
        """Optional: the wire bytes of ``block`` (``gyroservice simulate --format <name>``)."""
        raise NotImplementedError(f"driver {self.name!r} cannot encode a byte stream")

    def bytes_wanted(self, samples: int) -> int | None:
        """Optional: bytes that complete ``samples`` more samples (the bytes already held
        back counted), or None when the wire length is not fixed. The serial reader asks
        for that many, so the read that completes an alignment window returns at once."""
        return None


class CanDriver(Driver):
    """CAN messages in, samples out. Implement :meth:`feed_can`, :meth:`can_filters` and
    :meth:`reset`; :meth:`encode_can` is an optional hook (simulator and tests)."""

    kind: ClassVar[DriverKind] = "can"

    @abc.abstractmethod
    def feed_can(self, messages: list[can.Message]) -> ImuBlock:
        """Consume ``messages``; return completed samples. Never raises."""

    @abc.abstractmethod
    def can_filters(self) -> list[dict[str, int | bool]]:
        """The python-can filters (``can_id``, ``can_mask``, ``extended``) of the frames
        this driver reads; the bus is opened with them."""

    def encode_can(self, block: ImuBlock) -> list[can.Message]:
        """Optional: the CAN messages of ``block``."""
        raise NotImplementedError(f"driver {self.name!r} cannot encode CAN frames")


# ---------------------------------------------------------------------------- registry
class UnknownDriver(GyroserviceError, LookupError):
    """No installed distribution declares a driver of that name."""


class DriverLoadError(GyroserviceError, ImportError):
    """An entry point exists but does not load to a driver class; the message names the
    entry point, its module and its class."""


@dataclass(frozen=True)
class DriverInfo:
    """One installed driver, as ``gyroservice drivers`` lists it."""

    name: str
    kind: DriverKind
    options_schema: dict[str, Any]
    distribution: str | None  # "name version" of the distribution that declares it
    target: str  # "module:Class"

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "options_schema": self.options_schema,
                "distribution": self.distribution, "target": self.target}


def available_drivers() -> dict[str, importlib.metadata.EntryPoint]:
    """Driver name -> the entry point used for it, from every installed distribution (nothing
    is imported). A built-in's name is the built-in's; a name two third parties declare
    maps to the first of them and :func:`load_driver` refuses it (:mod:`gyroservice.plugins`)."""
    found = plugins.resolve(ENTRY_POINT_GROUP)
    return found.used | {name: eps[0] for name, eps in found.conflicts.items()}


def ignored_drivers() -> list[plugins.Ignored]:
    """Third-party driver entry points not used because a built-in has their name."""
    return plugins.resolve(ENTRY_POINT_GROUP).ignored


def _load(ep: importlib.metadata.EntryPoint) -> type[Driver]:
    found = plugins.resolve(ENTRY_POINT_GROUP)
    if ep.name in found.conflicts:
        raise DriverLoadError(found.conflict_text(ep.name))
    cls: type[Driver] = plugins.load(ep, (StreamDriver, CanDriver), DriverOptions, DriverLoadError)
    return cls


def load_driver(name: str) -> type[Driver]:
    """The driver class registered as ``name``; :class:`UnknownDriver` if none is,
    :class:`DriverLoadError` if its entry point is broken or two distributions declare it."""
    eps = available_drivers()
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise UnknownDriver(f"unknown driver {name!r} (installed: {known})")
    return _load(eps[name])


def make_driver(name: str, rate_hz: float, options: dict[str, Any] | None = None) -> Driver:
    """An instance of driver ``name`` for a unit at ``rate_hz`` with ``options``."""
    return load_driver(name)(rate_hz=rate_hz, options=options)


def installed_drivers() -> list[DriverInfo | DriverLoadError]:
    """Every installed driver, sorted by name; a broken entry point appears as its error."""
    out: list[DriverInfo | DriverLoadError] = []
    for name, ep in sorted(available_drivers().items()):
        try:
            cls = _load(ep)
        except DriverLoadError as e:
            out.append(e)
            continue
        out.append(DriverInfo(
            name=name, kind=cls.kind, options_schema=cls.Options.model_json_schema(),
            distribution=plugins.distribution_of(ep), target=ep.value,
        ))
    return out
