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
name is ignored under the bare name, with a warning naming its distribution, and selected
only by its qualified name ``"distribution:name"`` (``driver = "shadow-imu:kvh1750"``).

A plugin is code the project does not control: whatever its ``Options`` validators or its
``__init__`` raise beyond a refusal of the options is reported naming the plugin and its
distribution, as a config refusal (:func:`options_fault`, :func:`construct_driver`: exit 78,
no traceback), never as a crash of the daemon.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo

from . import plugins
from .errors import ConfigError, GyroserviceError
from .model_base import MAX_STRING_CHARS, check_files, resolve_path
from .ranges import Bounded, integer, real
from .samples import ImuBlock

if TYPE_CHECKING:  # python-can is imported by CAN drivers only
    import can

__all__ = [
    "ENTRY_POINT_GROUP",
    "Bounded",
    "CanDriver",
    "Driver",
    "DriverInfo",
    "DriverLoadError",
    "DriverOptions",
    "DriverStats",
    "StreamDriver",
    "UnknownDriver",
    "available_drivers",
    "checking_files",
    "config_path",
    "construct_driver",
    "driver_origin",
    "ignored_drivers",
    "installed_drivers",
    "integer",
    "load_driver",
    "make_driver",
    "options_fault",
    "real",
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
        return {
            "name": self.name,
            "kind": self.kind,
            "options_schema": self.options_schema,
            "distribution": self.distribution,
            "target": self.target,
        }


def available_drivers() -> dict[str, importlib.metadata.EntryPoint]:
    """Driver name -> the entry point used for it, from every installed distribution (nothing
    is imported): the names a config may use. A built-in's name is the built-in's; a name two
    third parties declare maps to the first of them and :func:`load_driver` refuses it
    (:mod:`gyroservice.plugins`); the entry points those two rules leave out are here by
    their qualified name ``"distribution:name"`` only."""
    found = plugins.resolve(ENTRY_POINT_GROUP, qualified=True)
    out = found.used | {name: eps[0] for name, eps in found.conflicts.items()}
    return out | _qualified_only(found)


def _qualified_only(found: plugins.Resolved) -> dict[str, importlib.metadata.EntryPoint]:
    """The qualified names of the entry points the bare name does not reach (shadowed by a
    built-in, or in conflict)."""
    hidden = [ep for eps in found.conflicts.values() for ep in eps]
    hidden += [ep for ep in plugins.group_entry_points(ENTRY_POINT_GROUP) if _shadowed(found, ep)]
    out: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in hidden:
        q = plugins.qualified_name(ep)
        if q is not None:
            out.setdefault(q, ep)
    return out


def _shadowed(found: plugins.Resolved, ep: importlib.metadata.EntryPoint) -> bool:
    return any(i.name == ep.name and i.target == ep.value for i in found.ignored)


def ignored_drivers() -> list[plugins.Ignored]:
    """Third-party driver entry points not used under their bare name because a built-in
    has it (each selectable by its ``select_as`` qualified name)."""
    return plugins.resolve(ENTRY_POINT_GROUP, qualified=True).ignored


def _load(ep: importlib.metadata.EntryPoint, qualified: bool = False) -> type[Driver]:
    found = plugins.resolve(ENTRY_POINT_GROUP, qualified=True)
    if not qualified and ep.name in found.conflicts:
        raise DriverLoadError(found.conflict_text(ep.name))
    cls: type[Driver] = plugins.load(ep, (StreamDriver, CanDriver), DriverOptions, DriverLoadError)
    return cls


def _entry_point(name: str) -> importlib.metadata.EntryPoint:
    """The entry point a bare or qualified driver name selects; UnknownDriver otherwise."""
    eps = available_drivers()
    ep = eps.get(name) or plugins.find_qualified(ENTRY_POINT_GROUP, name)
    if ep is None:
        known = ", ".join(sorted(eps)) or "none installed"
        raise UnknownDriver(f"unknown driver {name!r} (installed: {known})")
    return ep


def load_driver(name: str) -> type[Driver]:
    """The driver class registered as ``name`` (a bare name, or ``"distribution:name"``);
    :class:`UnknownDriver` if none is, :class:`DriverLoadError` if its entry point is broken
    or two distributions declare the bare name."""
    return _load(_entry_point(name), qualified=plugins.split_qualified(name) is not None)


def make_driver(name: str, rate_hz: float, options: dict[str, Any] | None = None) -> Driver:
    """An instance of driver ``name`` for a unit at ``rate_hz`` with ``options``."""
    return load_driver(name)(rate_hz=rate_hz, options=options)


def driver_origin(name: str) -> str:
    """Who wrote driver ``name``, for messages: ``"driver 'x' (module:Class) of dist 1.0"``."""
    try:
        ep = _entry_point(name)
    except LookupError:
        return f"driver {name!r}"
    return f"driver {name!r} ({ep.value}) of {plugins.distribution_of(ep) or 'an unknown distribution'}"


def _plugin_bug(name: str, what: str, exc: BaseException) -> str:
    return (
        f"{driver_origin(name)}: {what} raised {type(exc).__name__}: {exc} (a bug in the driver plugin, "
        "not in the config: report it to the plugin's authors, or choose another driver)"
    )


def options_fault(tables: Mapping[str, Any], context: Any) -> str:
    """Why validating the ``[input.<name>]`` ``tables`` raised something other than a
    validation error: the table whose driver's ``Options`` raises it (each validated alone),
    the plugin and its distribution named. The config raises it as a refusal of the table."""
    for name in sorted(tables):
        try:
            load_driver(name).Options.model_validate(tables[name], context=context)
        except (ValidationError, LookupError, ImportError):
            continue
        except Exception as exc:
            return _plugin_bug(name, "its options validator", exc)
    return "a driver's options validator raised an unexpected exception"


#: what a driver raises to refuse its options (a missing file, a value out of range); anything
#: else from its ``__init__`` is a bug in the plugin
_REFUSALS: tuple[type[BaseException], ...] = (ValueError, LookupError, OSError)


def construct_driver(
    name: str, rate_hz: float, options: dict[str, Any] | None = None, source: Any = None
) -> Driver:
    """Driver ``name`` built as ``run`` builds it (and, for a CAN driver, its filters asked
    for): the check-config and start-up check of the driver. Whatever the plugin raises is a
    :class:`~gyroservice.errors.ConfigError` naming the ``[input.<name>]`` keys (exit 78:
    restarting cannot make a driver's ``__init__`` work): a refusal of the options (ValueError,
    LookupError, OSError, cantools' errors) as such, anything else as a bug in the plugin,
    named with its distribution. ``source``: the config file, for the message."""
    opts = dict(options or {})
    try:
        driver = make_driver(name, rate_hz, opts)
        if driver.kind == "can" and isinstance(driver, CanDriver):
            driver.can_filters()
        return driver
    except ConfigError:
        raise
    except Exception as exc:
        keys = ", ".join(f"input.{name}.{k} = {v!r}" for k, v in opts.items())
        if isinstance(exc, _REFUSALS) or type(exc).__module__.startswith("cantools"):
            msg = f"input.driver = {name!r}: the driver refused its options ({keys or 'defaults'}): {exc}"
        else:
            msg = f"input.driver = {name!r}: " + _plugin_bug(name, "its start-up (__init__)", exc)
        raise ConfigError(msg, [(f"input.{name}", str(exc))], source) from None


def installed_drivers() -> list[DriverInfo | DriverLoadError]:
    """Every installed driver, sorted by name; a broken entry point appears as its error."""
    out: list[DriverInfo | DriverLoadError] = []
    found = plugins.resolve(ENTRY_POINT_GROUP, qualified=True)
    for name, ep in sorted((found.used | {n: eps[0] for n, eps in found.conflicts.items()}).items()):
        try:
            cls = _load(ep)
        except DriverLoadError as e:
            out.append(e)
            continue
        out.append(
            DriverInfo(
                name=name,
                kind=cls.kind,
                options_schema=cls.Options.model_json_schema(),
                distribution=plugins.distribution_of(ep),
                target=ep.value,
            )
        )
    return out
