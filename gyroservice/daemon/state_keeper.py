"""The hot start's state across restarts, for ``run`` and ``replay`` alike: :class:`StateKeeper`
reads the state file at start and hands the pipeline its check
(:class:`~gyroservice.engine.hot_start.HotStart`), and writes the good solution
(:meth:`~gyroservice.engine.pipeline.Pipeline.saved_solution`) at most every
``SAVE_EVERY_S`` when it changed (and at least every ``REFRESH_EVERY_S``), and at stop.

The clock: the live daemon counts the outage on the wall clock (UTC of the save to the first
sample); ``replay`` on the data clock (``data=True``): the first sample's data time minus the
saved sample's, when both recordings carry absolute time (candump logs; a CSV with UNIX
times). A recording whose data clock counts from 0 (the framed serial drivers) gives no age:
the saved state is then not restored (one WARNING says so), and what the replay writes carries
no wall time, so a live start does not restore it either.

Never raises for I/O: a state directory that is missing turns the hot start off (one INFO
line; systemd's ``StateDirectory=`` makes it), a write that fails is counted and logged once
per ``ERROR_LOG_EVERY_S``.
"""

from __future__ import annotations

import logging
import math
import os
import time
from typing import TYPE_CHECKING, Any

from ..engine.hot_start import HotStart, SavedSolution, is_absolute_time, sensor_identity
from ..state_file import read_state, state_path, write_state

if TYPE_CHECKING:
    from ..engine.pipeline import Pipeline

log = logging.getLogger("gyroservice.daemon")

#: a changed good solution is written at most this often (s, the keeper's clock)
SAVE_EVERY_S = 60.0
#: an unchanged one is written again after this (s): a crash then loses at most this much age
REFRESH_EVERY_S = 3600.0
ERROR_LOG_EVERY_S = 600.0
#: a heading or tilt change (rad) or a relative sigma change that makes a solution "changed"
CHANGE_RAD = 1e-4
CHANGE_SIGMA = 0.01


def config_identity(cfg: Any) -> str:
    """The sensor identity of a config (:func:`~gyroservice.engine.hot_start.sensor_identity`):
    driver, sensor profile, rate, driver options and ``[mounting]``."""
    inp, mo = cfg.input, cfg.mounting
    opts = inp.driver_options
    dumped = opts.model_dump(mode="json") if hasattr(opts, "model_dump") else opts
    mounting = {"mounting": mo.model_dump(mode="json"), "driver_options": dumped}
    return sensor_identity(inp.driver, inp.sensor, cfg.sensor_profile, float(inp.rate_hz), mounting)


class StateKeeper:
    """Reads and writes ``[state] directory`` (or ``directory``) for one config. ``data``:
    the replay's data clock (module docstring); ``create``: make the directory (``replay
    --state-dir``) instead of requiring it."""

    def __init__(self, cfg: Any, *, directory: str | None = None, data: bool = False, create: bool = False):
        self.directory = os.fspath(directory if directory is not None else cfg.state.directory)
        self.enabled = bool(cfg.alignment.hot_start)
        self.max_age_s = float(cfg.alignment.hot_start_max_age_s)
        self.identity = config_identity(cfg)
        self.data = data
        self.writes = 0
        self.write_errors = 0
        self.last_error: str | None = None
        self._last_at: float | None = None  # keeper clock at the last write
        self._last: SavedSolution | None = None
        self._error_logged_at: float | None = None
        if self.enabled and create:
            try:
                os.makedirs(self.directory, mode=0o750, exist_ok=True)
            except OSError as exc:
                log.warning("hot start off: cannot make the state directory %s: %s", self.directory, exc)
                self.enabled = False
        if self.enabled and not os.path.isdir(self.directory):
            log.info(
                "hot start off: the state directory %s does not exist (StateDirectory= makes it)",
                self.directory,
                extra={"event": "hot_start_off"},
            )
            self.enabled = False

    # ---------------------------------------------------------------- start
    def arm(self, pipe: Pipeline) -> None:
        """Hand ``pipe`` the saved state's check, made at its first sample (the outage ends
        there). A file that is not there: a cold start, no warning; one that is refused: one
        WARNING naming why (never trusted)."""
        if not self.enabled:
            return
        got = read_state(self.directory)
        if got.missing:
            return
        where = state_path(self.directory)
        saved: SavedSolution | None = None
        problem = got.problem
        if got.payload is not None:
            try:
                saved = SavedSolution.from_payload(got.payload)
            except ValueError as exc:
                problem = f"unreadable payload: {exc}"
        if saved is None:
            log.warning(
                "hot start: the state file %s is ignored: %s",
                where,
                problem,
                extra={"event": "hot_start_refused", "reason": problem},
            )
            pipe.start_info.hot_start = {
                "outcome": "not restored",
                "reason": f"state file ignored: {problem}",
            }
            return
        restored = saved

        def make(first_t_s: float) -> HotStart:
            if self.data:
                age = (
                    first_t_s - restored.data_t_s
                    if restored.data_time_absolute and is_absolute_time(first_t_s)
                    else None
                )
                basis = "data clock"
            else:
                age = None if restored.wall_utc_s is None else time.time() - restored.wall_utc_s
                basis = "wall clock"
            return HotStart(
                restored,
                pipe.site,
                pipe.profile,
                pipe.rate_hz,
                age_s=age,
                max_age_s=self.max_age_s,
                identity=self.identity,
                age_basis=basis,
            )

        pipe.arm_hot_start(make)

    # ---------------------------------------------------------------- saving
    def _clock(self, pipe: Pipeline) -> float | None:
        return pipe.last_t_s if self.data else time.monotonic()

    def _wall(self, pipe: Pipeline) -> float | None:
        if not self.data:
            return time.time()
        t = pipe.last_t_s
        return t if t is not None and is_absolute_time(t) else None

    def maybe_save(self, pipe: Pipeline) -> bool:
        """Write the good solution if one is due (rate-bounded, changed); True if written."""
        if not self.enabled:
            return False
        now = self._clock(pipe)
        if now is None or (self._last_at is not None and now - self._last_at < SAVE_EVERY_S):
            return False
        sol = pipe.saved_solution(self.identity, self._wall(pipe))
        if sol is None:
            return False
        stale = self._last_at is None or now - self._last_at >= REFRESH_EVERY_S
        if not stale and not self._changed(sol):
            return False
        return self._write(sol, now)

    def save_at_stop(self, pipe: Pipeline) -> bool:
        """At stop (and before a reload): the good solution, if there is one, whatever the rate."""
        if not self.enabled:
            return False
        sol = pipe.saved_solution(self.identity, self._wall(pipe))
        return False if sol is None else self._write(sol, self._clock(pipe))

    def _changed(self, sol: SavedSolution) -> bool:
        last = self._last
        if last is None:
            return True
        a, b = sol.euler_rad, last.euler_rad
        if any(
            abs((x - y + math.pi) % (2 * math.pi) - math.pi) > CHANGE_RAD for x, y in zip(a, b, strict=True)
        ):
            return True
        return abs(sol.heading_sigma_rad - last.heading_sigma_rad) > CHANGE_SIGMA * last.heading_sigma_rad

    def _write(self, sol: SavedSolution, now: float | None) -> bool:
        try:
            write_state(self.directory, sol.to_payload())
        except (OSError, ValueError) as exc:
            self.write_errors += 1
            self.last_error = str(exc)
            mono = time.monotonic()
            if self._error_logged_at is None or mono - self._error_logged_at >= ERROR_LOG_EVERY_S:
                self._error_logged_at = mono
                log.warning(
                    "hot start: cannot write the state file in %s: %s (%d failures)",
                    self.directory,
                    exc,
                    self.write_errors,
                    extra={"event": "state_write_failed"},
                )
            return False
        self.writes += 1
        self._last, self._last_at = sol, now
        return True

    def status(self) -> dict[str, Any]:
        """The ``state_file`` block of the status JSON."""
        return {
            "enabled": self.enabled,
            "path": state_path(self.directory),
            "writes": self.writes,
            "write_errors": self.write_errors,
            "last_error": self.last_error,
        }
