"""``[input]``: the transport, the driver and its per-driver option tables."""

from __future__ import annotations

import difflib
import functools
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from ..errors import ConfigError
from ..model_base import StrictModel as _Model
from ..model_base import base_dir as _base_dir
from ..model_base import refuse_control_chars
from ..model_base import resolve_url as _resolve_url
from ..ranges import Bounded, SampleRateHz, _num
from ..sensor_profile import SensorProfile
from ._base import Baudrate
from .profiles import _find_sensor_profile, load_sensor_profile

if TYPE_CHECKING:  # gyroservice.drivers imports this package: imported where used
    from ..drivers import Driver, DriverOptions


# --------------------------------------------------------------------------
# [input]; its [input.<driver>] tables are validated by each driver's own Options model
# (gyroservice.drivers): no driver is named here.
# --------------------------------------------------------------------------
#: python-can interfaces every python-can this package accepts (>= 4.3) has built in: these
#: names are valid without importing python-can, which takes 0.1-0.2 s (its I/O modules, asyncio,
#: its entry points) that ``replay --out`` and ``check-config`` otherwise never need
BUILTIN_CAN_INTERFACES = frozenset(
    {"socketcan", "socketcand", "virtual", "slcan", "pcan", "kvaser", "serial"}
)


def _check_can_interface(v: str) -> str:
    if v in BUILTIN_CAN_INTERFACES:
        return v
    try:
        from can.interfaces import VALID_INTERFACES
    except Exception:  # pragma: no cover - python-can always installed
        return v
    if VALID_INTERFACES and v not in VALID_INTERFACES:
        hint = difflib.get_close_matches(v, sorted(VALID_INTERFACES), n=1)
        extra = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(
            f"unknown python-can interface {v!r}{extra} (known: {', '.join(sorted(VALID_INTERFACES))})"
        )
    return v


#: A python-can interface name, checked against the installed python-can's list.
CanInterface = Annotated[str, AfterValidator(_check_can_interface)]


class CanBusConfig(_Model):
    """``[input.can]``: the bus a CAN IMU is on (transport = "can")."""

    interface: CanInterface = "socketcan"
    channel: str = "can0"
    # classic CAN: 10 kbit/s .. 1 Mbit/s
    bitrate: Annotated[int, Bounded(10_000, 1_000_000, "bit/s")] = 500000


def _installed_driver_names() -> list[str]:
    try:
        from ..drivers import available_drivers

        return sorted(available_drivers())
    except Exception:  # pragma: no cover - registry broken: no validation
        return []


def _driver_class(name: str) -> type[Driver]:
    """The driver registered as ``name`` (gyroservice.drivers); ValueError naming the broken
    entry point otherwise."""
    from ..drivers import load_driver

    try:
        return load_driver(name)
    except (LookupError, ImportError) as e:
        raise ValueError(str(e)) from None


@functools.lru_cache(maxsize=64)
def _tables_model(tables: tuple[tuple[str, type[BaseModel]], ...]) -> type[BaseModel]:
    """A model whose fields are the given ``[input.<name>]`` tables, so that pydantic names
    a bad option ``input.<name>.<key>``."""
    fields: dict[str, Any] = {
        f"t{i}": (m | None, Field(default=None, alias=name)) for i, (name, m) in enumerate(tables)
    }
    return create_model("DriverTables", __config__=ConfigDict(extra="forbid"), **fields)


def _driver_names_of_kind(kind: str) -> list[str]:
    from ..drivers import DriverInfo, installed_drivers

    return [d.name for d in installed_drivers() if isinstance(d, DriverInfo) and d.kind == kind]


class InputConfig(_Model):
    """``[input]``: where IMU data comes from and how to decode it."""

    driver: str
    transport: Literal["serial", "can", "file"] = "serial"
    url: str | None = None
    baudrate: Baudrate = 921600
    rate_hz: SampleRateHz | None = None  # None -> the sensor profile's rate_hz
    sensor: str = "fog100"
    reconnect_initial_s: Annotated[float, Bounded(0.01, 60, "s")] = 0.5
    reconnect_max_s: Annotated[float, Bounded(0.01, 3_600, "s")] = 10.0  # retry at least once an hour
    can: CanBusConfig = Field(default_factory=CanBusConfig)
    #: the ``[input.<driver>]`` tables named after installed drivers, as written; filled
    #: by the before-validator (the alias is not meant to be written by users) and
    #: validated by each driver's ``Options`` model
    driver_tables: dict[str, Any] = Field(default_factory=dict, alias="__driver_tables__", exclude=True)

    model_config = ConfigDict(extra="forbid", populate_by_name=False)

    _profile: SensorProfile | None = PrivateAttr(default=None)
    _options: dict[str, DriverOptions] = PrivateAttr(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _collect_driver_tables(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        known = {(f.alias or n) for n, f in cls.model_fields.items()}
        installed = set(_installed_driver_names())
        others = {}
        for key in list(data):
            if key not in known and key in installed:
                others[key] = data.pop(key)
        if others:
            data["__driver_tables__"] = others
        return data

    @model_validator(mode="wrap")
    @classmethod
    def _validate_driver_tables(cls, data: Any, handler: Any, info: ValidationInfo) -> Any:
        """Each ``[input.<name>]`` table through driver ``name``'s ``Options`` (all tables in
        one pass, so every bad option is reported)."""
        self = handler(data)
        if not self.driver_tables:
            return self
        named = tuple((name, _driver_class(name).Options) for name in sorted(self.driver_tables))
        model = _tables_model(named)
        try:
            got = model.model_validate(self.driver_tables, context=info.context)
        except ValidationError:
            raise
        except Exception:  # a bug in a plugin's validator: refused naming the plugin, no traceback
            from ..drivers import options_fault

            raise ValueError(options_fault(self.driver_tables, info.context)) from None
        self._options = {name: getattr(got, f"t{i}") for i, (name, _) in enumerate(named)}
        return self

    @classmethod
    def table_names(cls) -> list[str]:
        """Keys of the tables validated by name: the installed drivers."""
        return _installed_driver_names()

    @classmethod
    def table_model(cls, key: str) -> type[BaseModel] | None:
        """The options model of the ``[input.<key>]`` table (error messages use it)."""
        try:
            return _driver_class(key).Options
        except ValueError:
            return None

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
        refuse_control_chars(v)
        base = _base_dir(info)
        try:
            path = _find_sensor_profile(v, base)
            load_sensor_profile(path)
        except ConfigError as e:
            raise ValueError(str(e).replace("\n", "; ")) from None
        return str(path)

    @model_validator(mode="after")
    def _cross_checks(self) -> InputConfig:
        if self.transport in ("serial", "file") and not self.url:
            raise ValueError(f"url: required when transport = {self.transport!r}")
        kind = _driver_class(self.driver).kind if self.driver in _installed_driver_names() else None
        if self.transport == "can" and kind == "stream":
            raise ValueError(
                f"transport: driver {self.driver!r} decodes a byte stream; "
                f"transport 'can' needs a CAN driver ({', '.join(_driver_names_of_kind('can'))})"
            )
        if self.transport != "can" and kind == "can":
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
    def sensor_profile(self) -> SensorProfile:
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
        """The validated ``[input.<driver>]`` table as a dict ({} when there is none)."""
        opts = self._options.get(driver)
        return opts.driver_dict() if opts is not None else {}
