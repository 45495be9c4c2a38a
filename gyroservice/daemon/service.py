"""The gyroservice daemon: input -> driver -> stationarity -> aligner -> publishers.

Two layers:

* :class:`Pipeline` is synchronous and owns the signal processing state (driver,
  stationarity monitor, aligner, state machine, counters). It is driven by data:
  every duration is counted in samples at ``rate_hz``, never on the wall clock.
  ``replay`` drives it directly from a file; the daemon drives it from the input task.
* :class:`GyroService` is the asyncio daemon around it: the input task (serial /
  CAN / file transports with reconnect + exponential backoff), the publisher poll
  task (20 Hz, loop time), the status socket, sd_notify READY/STATUS/WATCHDOG and
  clean shutdown on SIGTERM/SIGINT; SIGHUP reloads the config.

Lifecycle (after uvicorn's ``Server``: startup / main_loop / shutdown, one stop flag,
signal handlers installed by a context manager that restores the previous ones) and
supervision (after python-can's ``Notifier``: a task's exception is kept, an error hook
is called, the service ends with it): every task is watched by a done-callback, and so
is the event loop's exception handler (status client handlers). Any unexpected
exception is logged with its traceback at once, the watchdog pings stop and
``run()`` returns 70 (EX_SOFTWARE) within ~1 s. Expected conditions stay handled
where they happen (InputLost: reconnect with backoff; a bad frame: counted by the
driver; a CAN send error: counted by the publisher). A config refusal at start-up
returns 78 (EX_CONFIG), another daemon on the same status socket 75 (EX_TEMPFAIL).

State machine (``AlignmentState`` names, as sent in the status PGN)::

    WAITING_STATIONARY --first stationary window--> ALIGNING --duration_s of
    stationary data--> ALIGNED ; any motion event --> MOTION --next stationary
    window--> ALIGNING ; input lost --> WAITING_STATIONARY (everything restarts)

With ``[navigation] enabled`` (the default) the first ALIGNED starts the navigator and
motion no longer leads to MOTION: ALIGNED (still / swaying), NAVIGATING (moving) and
DEGRADED (sigma above the limit, aiding lost) all publish (gyroservice.engine.navigation,
docs/design/navigation.md "In the daemon"). What follows is the alignment before it.

Samples reach the aligner only once the stationarity monitor has judged the
window they belong to stationary (the pipeline holds at most one window back),
so motion never leaks into an alignment. Once ALIGNED the aligner keeps
accumulating (its state is running sums: refining, no memory growth) and the
published solution is recomputed every ``REFINE_EVERY_S`` of data; with
``alignment.realign_interval_s`` set, the aligner is restarted after that much
data while the previous heading stays published until the new window completes.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime
import logging
import math
import os
import signal
import threading
import time
from typing import Any, Callable

# exit codes (sysexits.h, as systemd's RestartPreventExitStatus= expects them): gyroservice.errors
from ..canbus import CanHub
from ..errors import EX_OK, EX_SOFTWARE, ConfigError, exit_code, refusal_code
from ..integrity import INVALID, Integrity, IntegrityRule
from ..output.base import Output
from ..output.publisher import STALE_AFTER_S as INPUT_SILENT_S
from ..output.publisher import poll_delay_s
from ..output.registry import OutputOptionsError, build_outputs
from ..state import DaemonState  # noqa: F401  (re-exported: the one state enum)
from ..engine.options import EngineOptions
from ..engine.pipeline import ALIGNED, ALIGNING, FAULT, MOTION, WAITING, Pipeline  # noqa: F401  (re-exported)
from ..wire.nmea0183 import THS_MODE
from .transports import EndOfInput, InputLost

log = logging.getLogger("gyroservice.daemon")

POLL_PERIOD_S = 0.05  # publisher poll task, 20 Hz
# A live input that falls silent this long restarts the alignment: the unit may have
# been moved while nothing was seen, and sequence counters (7 bits on a KVH 1750 in
# Format A) cannot tell how long a longer gap was.
INPUT_SILENCE_RESTART_S = 2.0
# ... and one silent this long (INPUT_SILENT_S) is reported as such, with no heading in
# the status or sd_notify: the publishers' own staleness limit (127250 and HDT go "not
# available" then), so every output withdraws the heading together.

SHUTDOWN_TIMEOUT_S = 1.0  # tasks get this long to end after cancel()
HANDLED_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
AIDING_TASKS = ("aiding-nmea2000", "aiding-nmea0183")  # gyroservice.aiding.readers


def make_pipeline(cfg, **kwargs) -> Pipeline:
    """The engine for ``cfg`` (its options and its input driver); a driver that refuses its
    options (a DBC that does not parse, an option out of range) is raised as a ConfigError
    naming the ``[input.<driver>]`` keys."""
    from ..drivers import make_driver

    try:
        driver = make_driver(cfg.input.driver, float(cfg.input.rate_hz), cfg.input.driver_options)
        return Pipeline(EngineOptions.from_config(cfg), driver=driver, **kwargs)
    except ConfigError:
        raise
    except Exception as exc:
        # drivers refuse options with ValueError / LookupError / OSError (a missing file),
        # cantools with its own errors; anything else is a bug and propagates
        if not (isinstance(exc, (ValueError, LookupError, OSError))
                or type(exc).__module__.startswith("cantools")):
            raise
        d = cfg.input.driver
        keys = ", ".join(f"input.{d}.{k} = {v!r}" for k, v in cfg.input.driver_options.items())
        msg = f"input.driver = {d!r}: the driver refused its options ({keys or 'defaults'}): {exc}"
        raise ConfigError(msg, [(f"input.{d}", str(exc))], getattr(cfg, "_source", None)) from exc


class _RateMeter:
    """Input rate, samples per wall-clock second, over the last completed interval; before
    the first one completes, over the part seen so far (None before any sample)."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self._rate_hz: float | None = None
        self._t0: float | None = None
        self._t_last = 0.0
        self._n = 0

    @property
    def rate_hz(self) -> float | None:
        if self._rate_hz is not None:
            return self._rate_hz
        if self._t0 is not None and self._t_last > self._t0:
            return self._n / (self._t_last - self._t0)
        return None

    def add(self, n: int, now: float) -> None:
        if self._t0 is None:  # the first read opens the interval (it may hold a backlog)
            self._t0 = now
            return
        self._n += n
        self._t_last = now
        self.tick(now)

    def tick(self, now: float) -> None:
        if self._t0 is None:
            return
        dt = now - self._t0
        if dt >= self.interval_s:
            self._rate_hz = self._n / dt
            self._t0, self._n = now, 0


class GyroService:
    """The asyncio daemon. ``await service.run()`` returns the exit code: 0 after SIGTERM /
    SIGINT / :meth:`request_stop`, 70 after an unexpected exception in any task, 78 when
    the config (or the status socket path) is refused, 75 when another daemon holds the
    status socket.

    The outputs are the ones ``cfg.output`` enables (every registered kind,
    :mod:`gyroservice.output.registry`); ``publisher`` / ``writer0183`` may be injected
    (tests) in place of the ``nmea2000`` / ``nmea0183`` ones. ``stop_on_eof``: a file transport ends the service at EOF.
    ``config_path``: the file SIGHUP reloads (default: the one ``cfg`` was loaded from).
    ``on_error(exc)``: called once with the first unexpected exception (the service
    stops with 70 anyway). ``on_reload(cfg)``: called with a new config once applied
    (the CLI re-applies ``[logging]`` there). Raises ConfigError when the driver refuses
    its options (see :func:`make_pipeline`).
    """

    def __init__(self, cfg, *, publisher=None, writer0183=None, stop_on_eof: bool = False,
                 install_signals: bool = True, status_socket: str | None | bool = True,
                 config_path: str | os.PathLike | None = None,
                 on_error: Callable[[BaseException], None] | None = None,
                 on_reload: Callable[[Any], None] | None = None) -> None:
        self.cfg = cfg
        self.pipeline = make_pipeline(cfg, on_state=self._state_changed)
        self._injected: dict[str, Output] = {k: v for k, v in (("nmea2000", publisher), ("nmea0183", writer0183))
                                             if v is not None}
        self._outputs: dict[str, Output] = {}  # by config section, built by _make_outputs
        self.config_path = config_path if config_path is not None else getattr(cfg, "_source", None)
        self.on_error = on_error
        self.on_reload = on_reload
        self.exit_code = EX_OK
        self.failure: BaseException | None = None  # the first unexpected exception
        self._fault_where: str | None = None  # where it was raised (a task name, "status socket", ...)
        self.reloads = 0
        self._tasks: dict[str, asyncio.Task] = {}
        self._reload_wanted: asyncio.Event | None = None
        self._last_input_s: float | None = None  # loop time of the last data (or of the connect)
        self._silent_since_s: float | None = None  # loop time the input went silent, while it is
        self.stop_on_eof = stop_on_eof
        self.install_signals = install_signals
        if status_socket is True:
            self.status_path = cfg.status.socket
        else:
            self.status_path = status_socket or None
        self.rate = _RateMeter()
        self.reconnects = 0
        self.connected = False
        self.input_error: str | None = None
        self.started_monotonic = time.monotonic()
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._transport = None
        self._status_server = None
        self._stop_thread = threading.Event()
        self._aiding = None  # AidingReaders (gyroservice.aiding.readers), built with the outputs
        self._canbus: CanHub | None = None  # the CAN channels (gyroservice.canbus), made with the outputs
        self.integrity: Integrity = INVALID  # the verdict every output was last handed

    # ---------------------------------------------------------------- outputs
    def _make_outputs(self) -> None:
        if self._canbus is None:  # one can.Bus per CAN channel, for the outputs, the aiding and the input
            self._canbus = CanHub(self._loop)
        if not self._outputs:
            try:
                self._outputs = build_outputs(self.cfg, self._injected, canbus=self._canbus)
            except OutputOptionsError as exc:
                raise ConfigError(f"{exc.key}: {exc}", [(exc.key, str(exc))]) from exc
        if self._aiding is None:
            from ..aiding.readers import AidingReaders
            from .recorder import aiding_recorder_factory

            self._aiding = AidingReaders(self.cfg, lambda: self.pipeline, aiding_recorder_factory(self.cfg),
                                         canbus=self._canbus)

    @property
    def outputs(self) -> dict[str, Output]:
        """The running outputs by config section."""
        return dict(self._outputs)

    @property
    def publisher(self):
        return self._outputs.get("nmea2000")

    def integrity_rule(self) -> IntegrityRule:
        """The integrity rule of the running config: the one sigma limit, the aiding timeout."""
        return IntegrityRule(math.radians(self.cfg.navigation.degraded_sigma_deg), self.cfg.aiding.lost_after_s)

    # ---------------------------------------------------------------- status
    def _silence(self) -> tuple[float, str] | None:
        """(seconds, ISO UTC time) the live input has been silent, while it is."""
        if self._silent_since_s is None or self._loop is None:
            return None
        silent_s = self._loop.time() - self._silent_since_s
        since = datetime.datetime.fromtimestamp(time.time() - silent_s, datetime.timezone.utc)
        return silent_s, since.isoformat(timespec="milliseconds").replace("+00:00", "Z")

    def status_dict(self) -> dict[str, Any]:
        p = self.pipeline
        silence = self._silence()
        sol = p.solution if p.state.publishes_heading and silence is None else None
        snap = p.snapshot
        sigma_rad = snap.sigma_rad if sol is not None else None  # the one 65420 and THS carry
        pub = snap if sol is not None else None  # navigating: the navigator's, at the latest sample
        reason = p.state_reason
        if silence is not None:
            reason = f"input silent since {silence[1]} ({silence[0]:.1f} s): no heading"
        return {
            "state": p.state.value,  # DaemonState: its string value, as users read it
            "state_reason": reason,
            "input_silent_s": None if silence is None else round(silence[0], 2),
            "progress": round(p.progress, 1),
            "input_rate_hz": None if self.rate.rate_hz is None else round(self.rate.rate_hz, 2),
            "nominal_rate_hz": p.rate_hz,
            "samples": p.samples_in,
            "aligned_samples": p.aligned_samples,
            "needed_samples": p.needed_samples,
            "rejects": p.rejects(),
            "frames_ok": int(p.driver.stats.frames_ok),
            "bytes_skipped": int(p.driver.stats.bytes_skipped),
            "gaps": int(p.driver.stats.gaps),
            "heading_deg": None if pub is None or pub.heading_rad is None else math.degrees(pub.heading_rad),
            "heading_sigma_deg": None if sigma_rad is None else math.degrees(sigma_rad),
            "ths_mode": THS_MODE[self.integrity.verdict],
            "ths_mode_reason": self.integrity.reason,
            "roll_deg": None if pub is None or pub.roll_rad is None else math.degrees(pub.roll_rad),
            "pitch_deg": None if pub is None or pub.pitch_rad is None else math.degrees(pub.pitch_rad),
            "rate_of_turn_dps": None if pub is None or pub.rate_rad_s is None else math.degrees(pub.rate_rad_s),
            "motion_events": p.motion_events,
            "last_motion_reason": p.last_motion_reason,
            # the classifier's verdict on the last window (still, swaying, moving) and the
            # method of the last solution (auto: the part it used)
            "base_motion": None if p.base_motion is None else p.base_motion.value,
            "method_used": p.method_used,
            # the data the last solution used, of the window ("300 of 300 s")
            "data_used": p.data_used,
            # the gate's noise floor (from the profile, or learned from the data) and the
            # windows of zero-mean vibration it tolerated
            "noise_floor": p.monitor.noise_floor,
            "vibration_windows": p.monitor.vibration_windows,
            # robust means: blocks the last solution dropped as outliers (glitches, knocks)
            "rejected_blocks": _means_detail(p.solution, "rejected_blocks"),
            "rejected_s": _means_detail(p.solution, "rejected_s"),
            # sensor faults: bias steps flagged (gyroservice.faults), the last one, tilts seen
            "bias_steps": p.bias_steps.status(),
            "aiding": self._aiding_status(),
            "navigation": p.navigation_status(),
            "restarts": getattr(p, "restarts", 0),
            "last_restart_reason": getattr(p, "last_restart_reason", None),
            "connected": self.connected,
            "input_error": self.input_error,
            "reconnects": self.reconnects,
            "reloads": self.reloads,
            "uptime_s": round(time.monotonic() - self.started_monotonic, 3),
            "pid": os.getpid(),
        }

    def _aiding_status(self) -> dict[str, Any]:
        """``[aiding]`` inputs: per input connected / counters (received per record source,
        rejected by reason); what the pipeline took, per record source."""
        st = self._aiding.status() if self._aiding is not None else {"enabled": False}
        st["pipeline_received"] = dict(sorted(getattr(self.pipeline, "aid_received", {}).items()))
        return st

    def _state_changed(self, state: str, reason: str) -> None:
        from . import notify

        notify.status(self._status_line())

    def _status_line(self) -> str:
        p = self.pipeline
        silence = self._silence()
        if silence is not None:
            return f"input silent since {silence[1]} ({silence[0]:.1f} s): no heading ({p.state.lower()})"
        snap = p.snapshot
        if snap.publishes_heading and snap.heading_rad is not None:
            sigma = snap.sigma_rad
            sd = "n/a" if sigma is None else f"{math.degrees(sigma):.2f}"
            mode = " (estimated)" if self.integrity.estimated else ""
            what = {ALIGNED: "aligned"}.get(p.state, p.state.value.lower())
            return f"{what}: heading {math.degrees(snap.heading_rad):.2f} deg (1 sigma {sd}){mode}"
        if p.state == ALIGNING:
            return f"aligning: {p.aligned_samples / p.rate_hz:.0f} s of {p.needed_samples / p.rate_hz:.0f} s"
        if p.state == MOTION:
            return f"motion: {p.last_motion_reason}"
        return f"waiting: {p.state_reason}"

    # ---------------------------------------------------------------- lifecycle
    def request_stop(self) -> None:
        """Thread-safe: ask the service to stop."""
        self._stop_thread.set()
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:  # the loop closed in between: it has stopped already
                pass

    async def run(self) -> int:
        """startup -> main_loop -> shutdown; returns the exit code (see the class)."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._reload_wanted = asyncio.Event()
        if self._stop_thread.is_set():
            self._stop.set()
        self._loop.set_exception_handler(self._loop_exception)
        with self._capture_signals():
            try:
                await self.startup()
            except Exception as exc:
                code = refusal_code(exc)
                if code is None:
                    self._fail("startup", exc)
                else:
                    log.error("refused to start: %s", exc, extra={"event": "refused", "exit_code": code})
                    self.exit_code = code
            else:
                await self.main_loop()
            finally:
                await self.shutdown()
        return self.exit_code

    async def startup(self) -> None:
        from ..config import heading_floor_warning
        from . import notify

        warn = heading_floor_warning(self.cfg)
        if warn:
            log.warning(warn)
        if self.status_path:
            from .status import start_status_server

            self._status_server = await start_status_server(
                self.status_path, self.status_dict, on_error=lambda exc: self._fail("status socket", exc))
        self._make_outputs()
        self._start_tasks()
        wd = notify.watchdog_interval_s()
        if wd:
            self._spawn(self._watchdog_task(wd), "watchdog")
        notify.ready(self._status_line())
        log.info("started", extra={"event": "start", "driver": self.cfg.input.driver,
                                   "transport": self.cfg.input.transport, "url": self.cfg.input.url})

    async def main_loop(self) -> None:
        """Wait for the stop flag; run a reload (SIGHUP) in between."""
        while not self._stop.is_set():
            waits = [asyncio.ensure_future(self._stop.wait()), asyncio.ensure_future(self._reload_wanted.wait())]
            try:
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for w in waits:
                    w.cancel()
            if self._reload_wanted.is_set() and not self._stop.is_set():
                self._reload_wanted.clear()
                await self.reload()

    async def shutdown(self) -> None:
        from . import notify

        notify.stopping("stopping" if self.failure is None else f"fault: {self._fault_text()}")
        log.info("stopping", extra={"event": "stop", "exit_code": self.exit_code})
        self._stop_thread.set()
        await self._cancel(list(self._tasks))
        self._close()

    # ---------------------------------------------------------------- supervision
    def _spawn(self, coro, name: str) -> asyncio.Task:
        task = asyncio.create_task(coro, name=name)
        self._tasks[name] = task
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task) -> None:
        if self._tasks.get(task.get_name()) is task:
            del self._tasks[task.get_name()]
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self._fail(f"task {task.get_name()}", exc)

    def _loop_exception(self, loop, context: dict) -> None:
        """Exceptions asyncio would only log (callbacks, status client handlers): fatal too."""
        exc = context.get("exception")
        if exc is None or isinstance(exc, asyncio.CancelledError):
            loop.default_exception_handler(context)
            return
        self._fail(context.get("message") or "event loop", exc)

    def _fail(self, where: str, exc: BaseException) -> None:
        """An unexpected exception: log its traceback now, stop pinging the watchdog, stop
        with EX_SOFTWARE. Only the first one sets the exit; later ones are logged."""
        if self.failure is not None:
            log.error("also failed in %s: %r", where, exc, exc_info=exc)
            return
        from . import notify

        self.failure, self.exit_code, self._fault_where = exc, EX_SOFTWARE, where
        log.critical("unexpected exception in %s: %s: %s; exiting with %d (EX_SOFTWARE)", where,
                     type(exc).__name__, exc, EX_SOFTWARE, exc_info=exc, extra={"event": "crash", "where": where})
        notify.status(f"fault: {self._fault_text()}")
        if self.on_error is not None:
            try:
                self.on_error(exc)
            except Exception:  # pragma: no cover - the hook must not mask the failure
                log.exception("error hook failed")
        if self._stop is not None:
            self._stop.set()

    def _fault_text(self) -> str:
        exc = self.failure
        return f"{self._fault_where}: {type(exc).__name__}: {exc}"

    async def _cancel(self, names: list[str]) -> None:
        tasks = [self._tasks[n] for n in names if n in self._tasks]
        for t in tasks:
            t.cancel()
        if tasks:
            _, pending = await asyncio.wait(tasks, timeout=SHUTDOWN_TIMEOUT_S)
            for t in pending:
                log.error("task %s did not end within %.1f s", t.get_name(), SHUTDOWN_TIMEOUT_S)

    @contextlib.contextmanager
    def _capture_signals(self):
        """SIGTERM / SIGINT stop, SIGHUP reloads, while the service runs; the previous
        handlers are restored afterwards (so an embedding program gets its own back)."""
        installed = []
        if self.install_signals:
            for sig in HANDLED_SIGNALS:
                previous = signal.getsignal(sig)
                try:
                    self._loop.add_signal_handler(sig, self._on_signal, sig)
                except (NotImplementedError, RuntimeError, ValueError):  # pragma: no cover
                    continue
                installed.append((sig, previous))
        try:
            yield
        finally:
            for sig, previous in installed:
                self._loop.remove_signal_handler(sig)
                if previous is not None:
                    signal.signal(sig, previous)

    def _on_signal(self, sig) -> None:
        log.info("signal %s received", signal.Signals(sig).name, extra={"event": "signal"})
        if sig == signal.SIGHUP:
            self._reload_wanted.set()
        else:
            self._stop.set()

    # ---------------------------------------------------------------- reload (SIGHUP)
    async def reload(self) -> bool:
        """Re-read ``config_path``. The new config is validated first (load_config, and the
        driver built): a refused one is logged and the running one kept. A good one
        replaces the pipeline, the input and the outputs it built (the alignment starts
        again: the new config may change anything it depends on). ``[status] socket``
        cannot change on a reload. Returns True when the new config was applied."""
        from ..config import load_config
        from . import notify

        notify.reloading()
        try:
            if self.config_path is None:
                raise ConfigError("no config file to reload (the service was started from a config object)")
            new = load_config(self.config_path)
            if self.status_path and new.status.socket != self.cfg.status.socket:
                raise ConfigError(f"status.socket: cannot change on a reload ({self.cfg.status.socket} -> "
                                  f"{new.status.socket}); restart the service", [("status.socket", "changed")])
            pipe = make_pipeline(new, on_state=self._state_changed)
        except ConfigError as exc:
            log.error("reload refused, the running config is kept: %s", exc, extra={"event": "reload_refused"})
            notify.ready(self._status_line())
            return False
        log.info("reloading %s", self.config_path, extra={"event": "reload"})
        await self._cancel(["input", "poll", *AIDING_TASKS])
        self._close_transport()
        self._close_outputs(built_only=True)
        self._close_aiding()
        self.cfg, self.pipeline = new, pipe
        self.rate = _RateMeter()
        self.connected, self.input_error = False, None
        self._last_input_s = self._silent_since_s = None
        self._make_outputs()
        self._start_tasks()
        self.reloads += 1
        if self.on_reload is not None:
            self.on_reload(new)
        notify.ready(self._status_line())
        log.info("reloaded %s", self.config_path, extra={"event": "reloaded"})
        return True

    def _start_tasks(self) -> None:
        self._spawn(self._input_task(), "input")
        self._spawn(self._poll_task(), "poll")
        if self._aiding is not None:
            for name, coro in self._aiding.tasks().items():
                self._spawn(coro, name)

    def _close_aiding(self) -> None:
        aiding, self._aiding = self._aiding, None
        if aiding is not None:
            aiding.close()

    def _close(self) -> None:
        if self._status_server is not None:
            self._status_server.close()  # removes our socket (only ours), releases the lock
            self._status_server = None
        self._close_transport()
        self._close_outputs()
        self._close_aiding()
        if self._canbus is not None:
            self._canbus.close()

    def _close_outputs(self, built_only: bool = False) -> None:
        """Close every output (``built_only``: the ones built from the config, which are
        then dropped; injected ones stay)."""
        for section, out in list(self._outputs.items()):
            if built_only and self._injected.get(section) is out:
                continue
            try:
                out.close()
            except OSError as exc:  # pragma: no cover
                log.warning("closing output: %s", exc)
        if built_only:
            self._outputs = {}

    # ---------------------------------------------------------------- tasks
    async def _poll_task(self) -> None:
        loop = asyncio.get_running_loop()
        initial_s, max_s = self.cfg.input.reconnect_initial_s, self.cfg.input.reconnect_max_s
        failing: dict[str, tuple[float, float]] = {}  # section -> (failing since / last reopen, backoff)
        # The outputs count and log their own I/O errors (CAN / serial); anything else they
        # raise is a bug and ends the task (the supervisor exits 70). An output in failure is
        # reopened with the input's backoff.
        while True:
            now = loop.time()
            self.rate.tick(now)
            self._check_input_silence(now)
            for section, out in self._outputs.items():
                out.poll(now)
                if not getattr(out, "in_failure", False):
                    failing.pop(section, None)
                    continue
                since, backoff = failing.get(section, (now, initial_s))
                if section in failing and now - since >= backoff:
                    log.info("reopening %s", getattr(out, "label", section))
                    ok = out.reopen()
                    since, backoff = now, initial_s if ok else min(backoff * 2, max_s)
                failing[section] = (since, backoff)
            # sleep to the next due send (the 100 ms grid), at most one poll period
            await asyncio.sleep(poll_delay_s(self._outputs.values(), loop.time(), POLL_PERIOD_S))

    def _check_input_silence(self, now: float) -> None:
        """A connected live input that has sent nothing for INPUT_SILENT_S: the heading is
        withdrawn from the status and sd_notify (the publishers' staleness limit withdraws
        it from 127250 / HDT at the same time); after INPUT_SILENCE_RESTART_S the
        alignment restarts (state WAITING_STATIONARY, the reason says since when)."""
        from . import notify

        last = self._last_input_s
        if last is None or not self.connected or now - last <= INPUT_SILENT_S:
            return
        pipe = self.pipeline
        if self._silent_since_s is None:
            self._silent_since_s = last
            log.warning("input silent for %.1f s: heading withdrawn", now - last,
                        extra={"event": "input_silent"})
            notify.status(self._status_line())
        if now - last > INPUT_SILENCE_RESTART_S and pipe.state != WAITING:
            _, since = self._silence()
            log.warning("input silent for %.1f s: restarting the alignment", now - last,
                        extra={"event": "input_gap"})
            pipe.restart(f"input silent since {since}: the unit may have moved unseen")
            self._deliver()

    def _input_resumed(self, now: float) -> None:
        """Data again after a silence (see _check_input_silence)."""
        from . import notify

        if self._silent_since_s is not None:
            log.info("input back after %.1f s of silence", now - self._silent_since_s,
                     extra={"event": "input_back"})
            self._silent_since_s = None
            notify.status(self._status_line())
        self._last_input_s = now

    async def _watchdog_task(self, period_s: float) -> None:
        from . import notify

        while self.failure is None:  # after a fault: no more pings (systemd's watchdog fires)
            notify.watchdog()
            await asyncio.sleep(period_s)

    def _deliver(self) -> None:
        """The current solution and its one integrity verdict to every output."""
        self._update_integrity()
        snapshot = self.pipeline.snapshot.published()  # heading, yaw and rate only in a publishing state
        for out in self._outputs.values():
            out.update(snapshot, self.integrity)

    def _update_integrity(self) -> None:
        """The verdict (valid / estimated / invalid) from the state, the published heading
        and sigma and the aiding's age; a change is logged and goes to sd_notify."""
        p = self.pipeline
        age_s = self._aiding.age_s() if self._aiding is not None else None
        snap = p.snapshot
        verdict = self.integrity_rule().judge(p.state, snap.heading_rad, snap.sigma_rad, age_s, p.state_reason)
        if verdict != self.integrity:
            before, self.integrity = self.integrity, verdict

            def kind(v: Integrity) -> tuple[str, str]:  # the verdict and the kind of reason, not the sigma it quotes
                return v.verdict.value, (v.reason or "").split(" ")[0]

            if (verdict.estimated or before.estimated) and kind(verdict) != kind(before):
                from . import notify

                mode = THS_MODE[verdict.verdict]
                log.info("heading integrity %s%s", mode, f" ({verdict.reason})" if verdict.reason else "",
                         extra={"event": "integrity", "ths_mode": mode, "integrity": verdict.verdict.value,
                                "reason": verdict.reason})
                notify.status(self._status_line())

    def _publish_heading_now(self, now: float) -> None:
        """A heading just became available: outputs that can (``send_fix_now``: the NMEA
        2000 publisher's 127250/127251) send it now, not at their next slot of the poll
        task (the schedule continues from here)."""
        for out in self._outputs.values():
            kick = getattr(out, "send_fix_now", None)
            if kick is not None:
                kick()
                out.poll(now)

    async def _input_task(self) -> None:
        """Open the input (retried with backoff while it is unavailable), stream it through
        the pipeline, reopen it when it is lost; returns at the end of an input file."""
        loop = asyncio.get_running_loop()
        inp = self.cfg.input
        delay = inp.reconnect_initial_s
        first = True
        while not self._stop_thread.is_set():
            if not await self._open_input(loop, delay):
                await asyncio.sleep(delay)
                delay = min(delay * 2, inp.reconnect_max_s)
                continue
            if not first:
                self.reconnects += 1
            first = False
            try:
                flowed, lost = await self._stream(loop)
            except EndOfInput:
                log.info("end of input file %s", inp.url)
                self._close_transport()
                self.connected = False
                if self.stop_on_eof:
                    self._stop.set()
                return
            if flowed:
                delay = inp.reconnect_initial_s  # data flowed: the backoff starts again
            if lost is not None:
                log.warning("input lost: %s; reconnecting in %.2f s", lost, delay,
                            extra={"event": "input_lost"})
                self.input_error = str(lost)
            self._close_transport()
            self.connected = False
            self._last_input_s = self._silent_since_s = None
            self.pipeline.restart("input lost")
            self._deliver()
            await asyncio.sleep(delay)
            delay = min(delay * 2, inp.reconnect_max_s)

    async def _open_input(self, loop: asyncio.AbstractEventLoop, delay_s: float) -> bool:
        """Open the configured input; False (logged once per distinct error) when it is
        unavailable, the caller retrying after ``delay_s``."""
        from .transports import open_input

        driver = self.pipeline.driver
        filters = driver.can_filters() if driver.kind == "can" else None
        try:
            self._transport = await loop.run_in_executor(None, open_input, self.cfg, filters, self._canbus)
        except InputLost as exc:
            if self.input_error != str(exc):
                log.warning("input unavailable: %s; retrying in %.2f s", exc, delay_s)
            self.input_error = str(exc)
            return False
        self.connected = True
        self.input_error = None
        if self._aiding is not None:
            self._aiding.new_session()  # the aiding log follows the raw recording's sessions
        log.info("input connected: %s", self._transport.describe(), extra={"event": "connected"})
        return True

    async def _stream(self, loop: asyncio.AbstractEventLoop) -> tuple[bool, InputLost | None]:
        """Read the open transport into the pipeline until it is lost or the daemon stops.
        Returns (samples came through, the loss or None); EndOfInput propagates."""
        pipe = self.pipeline
        kind = pipe.driver.kind
        read = self._transport.read
        sized = bool(getattr(self._transport, "sized_reads", False)) and kind != "can"
        live = self.cfg.input.transport != "file"
        flowed = False
        if live:
            self._last_input_s = loop.time()  # silent from here if nothing comes
        try:
            while not self._stop_thread.is_set():
                if sized:
                    data = await loop.run_in_executor(None, read, pipe.bytes_wanted())
                else:
                    data = await loop.run_in_executor(None, read)
                if not data:
                    continue
                if live:  # a gap long enough to restart the alignment is the poll loop's to see
                    self._input_resumed(loop.time())
                aligned_before = pipe.alignments
                n = pipe.feed_can(data) if kind == "can" else pipe.feed_bytes(data)
                if n:
                    now = loop.time()
                    self.rate.add(n, now)
                    flowed = True
                    self._deliver()
                    if pipe.alignments != aligned_before and pipe.state == ALIGNED:
                        self._publish_heading_now(now)
        except InputLost as exc:
            return flowed, exc
        return flowed, None

    def _close_transport(self) -> None:
        if self._transport is not None:
            try:
                self._transport.close()
            finally:
                self._transport = None


def _means_detail(sol: Any, key: str) -> Any:
    """``sol.details["means"][key]`` (the robust-means record of a static solution), or None."""
    means = getattr(sol, "details", {}).get("means") if sol is not None else None
    return means.get(key) if isinstance(means, dict) else None


def run_service(cfg, **kwargs) -> int:
    """Blocking entry point: run the daemon until SIGTERM/SIGINT; returns the exit code
    (70 after an unexpected exception, 78 when the config is refused; see GyroService)."""
    try:
        service = GyroService(cfg, **kwargs)
    except ConfigError as exc:
        code = exit_code(exc)
        log.error("refused to start: %s", exc, extra={"event": "refused", "exit_code": code})
        return code
    except Exception as exc:  # a bug while building the pipeline
        log.critical("unexpected exception at start-up: %s: %s; exiting with %d (EX_SOFTWARE)",
                     type(exc).__name__, exc, EX_SOFTWARE, exc_info=exc, extra={"event": "crash"})
        return EX_SOFTWARE
    return asyncio.run(service.run())
