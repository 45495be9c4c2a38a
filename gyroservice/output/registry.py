"""The outputs, registered by their ``[output.<section>]`` table.

A new output is one file: it defines its class (an :class:`~gyroservice.output.base.Output`),
a pydantic model of its table and a factory, and calls :func:`register_output` at import::

    register_output(OutputKind("nmea0183_aux", build=make_aux, options=AuxOptions))

The config then accepts ``[output.nmea0183_aux]`` (validated by ``AuxOptions``: a misspelt
key is refused like any other), and the daemon builds it, feeds it every solution with the
one integrity verdict and polls, reopens and closes it with the others. The built-in
outputs (``nmea2000``, ``nmea0183``) are registered here; their tables are part of the
config model. ``tss1`` (gyroservice.output.tss1) is registered here too, as a plug-in
would be (its table validated by its own model). A second registration under a taken
name is refused (ValueError), so a plug-in cannot shadow a built-in.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..errors import GyroserviceError
from . import tss1 as _tss1
from .base import Output
from .nmea0183_net import NetOptions, parse_url, port_factory
from .publisher import Nmea0183Writer, publisher_from_config

if TYPE_CHECKING:
    from pydantic import BaseModel

    from ..canbus import CanHub


class OutputOptionsError(GyroserviceError, ValueError):
    """An output refused its options; ``key`` is the dotted config key to blame."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class OutputKind:
    """One kind of output. ``section``: its table under ``[output]``; ``build(cfg, table)``:
    the output (None when its table disables it), ``table`` the validated table;
    ``options``: the pydantic model of the table (None for a built-in, whose table is a
    field of the config model); ``on_can``: the output puts frames on a CAN channel, and
    ``build(cfg, table, canbus)`` gets the daemon's :class:`~gyroservice.canbus.CanHub` (one
    bus per channel, shared with the aiding reader and a CAN IMU)."""

    section: str
    build: Callable[..., Output | None]
    options: type[BaseModel] | None = None
    on_can: bool = False
    #: ``build_file(cfg, table)``: the output for ``gyroservice replay`` (its file started
    #: empty); None: ``build``
    build_file: Callable[..., Output | None] | None = None

    def __post_init__(self) -> None:
        if not self.section.isidentifier() or self.section != self.section.lower():
            raise ValueError(f"output section must be a lower-case identifier (got {self.section!r})")


_KINDS: dict[str, OutputKind] = {}


def register_output(kind: OutputKind) -> OutputKind:
    """Add ``kind``; a section already registered (a built-in included) is refused."""
    if kind.section in _KINDS:
        raise ValueError(
            f"output [output.{kind.section}] is already registered "
            f"({_KINDS[kind.section].build!r}); choose another section name"
        )
    _KINDS[kind.section] = kind
    return kind


def unregister_output(section: str) -> None:
    """Remove a plug-in output (tests); a built-in cannot be removed."""
    if section in BUILTIN_SECTIONS:
        raise ValueError(f"[output.{section}] is built in")
    _KINDS.pop(section, None)


def output_kinds() -> Mapping[str, OutputKind]:
    """The registered kinds by section, built-ins first."""
    return dict(_KINDS)


def plugin_options(section: str) -> type[BaseModel] | None:
    """The options model of a registered plug-in section (None: not a plug-in)."""
    kind = _KINDS.get(section)
    return None if kind is None else kind.options


def table_of(cfg: Any, section: str) -> Any:
    """The validated ``[output.<section>]`` table of ``cfg`` (None when absent)."""
    out = cfg.output
    if section in BUILTIN_SECTIONS:
        return getattr(out, section)
    return out.plugins.get(section)


def build_outputs(
    cfg: Any, injected: Mapping[str, Output | None] | None = None, *, canbus: CanHub | None = None
) -> dict[str, Output]:
    """The outputs ``cfg`` enables, by section, in registration order; ``injected`` ones
    (tests) replace the one of their section; ``canbus``: the daemon's CAN channels, for the
    kinds ``on_can``. Raises :class:`OutputOptionsError` when one refuses its table."""
    injected = injected or {}
    outputs: dict[str, Output] = {}
    for section, kind in _KINDS.items():
        if injected.get(section) is not None:
            outputs[section] = injected[section]  # type: ignore[assignment]
            continue
        table = table_of(cfg, section)
        if table is None:
            continue
        built = kind.build(cfg, table, canbus) if kind.on_can else kind.build(cfg, table)
        if built is not None:
            outputs[section] = built
    return outputs


def file_outputs(cfg: Any) -> dict[str, Output]:
    """The enabled outputs of ``cfg`` whose ``url`` is a ``file:`` (not on CAN), by section,
    each file started empty: what ``gyroservice replay`` writes, data-clocked, so an output
    can be checked offline. Raises :class:`OutputOptionsError` when one refuses its table."""
    outputs: dict[str, Output] = {}
    for section, kind in _KINDS.items():
        table = table_of(cfg, section)
        url = getattr(table, "url", None)
        if kind.on_can or not getattr(table, "enabled", False) or not isinstance(url, str):
            continue
        if not url.lower().startswith("file:"):
            continue
        if section == "nmea0183":
            writer = nmea0183_writer(table, truncate_file=True)
            if writer.port is None:  # the writer logged why
                raise OutputOptionsError(f"output.{section}.url", f"cannot open {url}")
            built: Output | None = writer
        else:
            built = (kind.build_file or kind.build)(cfg, table)
            if built is not None and getattr(built, "port", True) is None:  # it logged why
                built.close()
                raise OutputOptionsError(f"output.{section}.url", f"cannot open {url}")
        if built is not None:
            outputs[section] = built
    return outputs


# ---------------------------------------------------------------- built-in outputs
def _nmea2000(cfg: Any, table: Any, canbus: CanHub | None) -> Output | None:
    if not table.enabled:
        return None
    try:
        return publisher_from_config(cfg, canbus=canbus)
    except (ValueError, NotImplementedError, OSError) as exc:  # CanInterfaceNotImplementedError too
        key = "output.nmea2000.log" if isinstance(exc, OSError) else "output.nmea2000.interface"
        raise OutputOptionsError(key, str(exc)) from exc


def nmea0183_writer(table: Any, *, truncate_file: bool = False) -> Nmea0183Writer:
    """The 0183 writer of an ``[output.nmea0183]`` table: on a serial port, or on the UDP,
    TCP or file port its URL names (``truncate_file``: a ``file:`` starts empty)."""
    kwargs: dict[str, Any] = {}
    if parse_url(table.url) is not None:
        options = NetOptions(
            iec61162_450=table.iec61162_450,
            source=table.tag_source,
            line_count=table.line_count,
            broadcast=table.broadcast,
            multicast_ttl=table.multicast_ttl,
            max_clients=table.max_clients,
            client_buffer_bytes=table.client_buffer_bytes,
        )
        kwargs["serial_factory"] = port_factory(options, truncate_file=truncate_file)
    return Nmea0183Writer(
        table.url,
        table.baudrate,
        rate_hz=table.rate_hz,
        talker=table.talker,
        sentences=tuple(table.sentences),
        **kwargs,
    )


def _nmea0183(cfg: Any, table: Any) -> Output | None:
    if not table.enabled:
        return None
    return nmea0183_writer(table)


BUILTIN_SECTIONS = ("nmea2000", "nmea0183")
register_output(OutputKind("nmea2000", _nmea2000, on_can=True))
register_output(OutputKind("nmea0183", _nmea0183))
register_output(OutputKind("tss1", _tss1.build, options=_tss1.Tss1Options, build_file=_tss1.build_file))

__all__ = [
    "BUILTIN_SECTIONS",
    "OutputKind",
    "OutputOptionsError",
    "build_outputs",
    "file_outputs",
    "nmea0183_writer",
    "output_kinds",
    "plugin_options",
    "register_output",
    "table_of",
    "unregister_output",
]
