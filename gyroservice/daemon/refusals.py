"""What the daemon refuses to start (or reload) with, each refusal a :class:`ConfigError`
naming the keys: a driver that refuses its options, an output table its model refuses, a
``[status] socket`` changed on a reload. ``run`` and SIGHUP share these functions; the
exit code of a refusal is :func:`gyroservice.errors.exit_code`'s (78, EX_CONFIG)."""

from __future__ import annotations

from typing import Any

from ..canbus import CanHub
from ..drivers import construct_driver
from ..engine.options import EngineOptions
from ..engine.pipeline import Pipeline
from ..errors import ConfigError
from ..output.base import Output
from ..output.registry import OutputOptionsError, build_outputs


def make_pipeline(cfg: Any, **kwargs: Any) -> Pipeline:
    """The engine for ``cfg`` (its options and its input driver); a driver that refuses its
    options (a DBC that does not parse, an option out of range) is raised as a ConfigError
    naming the ``[input.<driver>]`` keys. ``kwargs`` go to :class:`Pipeline` (``on_state``)."""
    try:
        # every exception of the plugin a ConfigError naming it (check-config makes the same check)
        inp = cfg.input
        driver = construct_driver(
            inp.driver, float(inp.rate_hz), inp.driver_options, getattr(cfg, "_source", None)
        )
        return Pipeline(EngineOptions.from_config(cfg), driver=driver, **kwargs)
    except ConfigError:
        raise
    except Exception as exc:
        # drivers refuse options with ValueError / LookupError / OSError (a missing file),
        # cantools with its own errors; anything else is a bug and propagates
        if not (
            isinstance(exc, (ValueError, LookupError, OSError)) or type(exc).__module__.startswith("cantools")
        ):
            raise
        d = cfg.input.driver
        keys = ", ".join(f"input.{d}.{k} = {v!r}" for k, v in cfg.input.driver_options.items())
        msg = f"input.driver = {d!r}: the driver refused its options ({keys or 'defaults'}): {exc}"
        raise ConfigError(msg, [(f"input.{d}", str(exc))], getattr(cfg, "_source", None)) from exc


def make_outputs(cfg: Any, injected: dict[str, Output], canbus: CanHub | None = None) -> dict[str, Output]:
    """The outputs ``cfg.output`` enables, by config section (``injected`` ones in place of
    their section's; ``canbus``: the daemon's CAN channels); a table an output's model
    refuses is a ConfigError naming its key."""
    try:
        return build_outputs(cfg, injected, canbus=canbus)
    except OutputOptionsError as exc:
        raise ConfigError(f"{exc.key}: {exc}", [(exc.key, str(exc))]) from exc


def check_reload(running: Any, new: Any, status_served: bool) -> None:
    """Raise a ConfigError when ``new`` changes what a reload cannot: ``[status] socket``
    while the running daemon serves one (``status_served``), ``[status.http]`` (the page's
    server keeps its address)."""
    if status_served and new.status.socket != running.status.socket:
        raise ConfigError(
            f"status.socket: cannot change on a reload ({running.status.socket} -> "
            f"{new.status.socket}); restart the service",
            [("status.socket", "changed")],
        )
    was, now = running.status.http, new.status.http
    if (was and was.listen) != (now and now.listen):
        raise ConfigError(
            f"status.http: cannot change on a reload ({was and was.listen} -> {now and now.listen}); "
            f"restart the service",
            [("status.http", "changed")],
        )


__all__ = ["check_reload", "make_outputs", "make_pipeline"]
