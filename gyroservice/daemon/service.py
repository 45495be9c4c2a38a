"""The gyroservice daemon's lifecycle: :class:`GyroService` starts the parts, runs until a
stop, reloads on SIGHUP and shuts down. Each other job has its module:

* :mod:`.input`: the input task (serial / CAN / file transports with reconnect and
  exponential backoff, the silence watch), feeding the synchronous engine
  (:class:`~gyroservice.engine.pipeline.Pipeline`: every duration counted in samples);
* :mod:`.outputs`: the registry's outputs, handed every solution with the one integrity
  verdict, polled at 20 Hz (loop time), reopened with backoff;
* :mod:`.status`: the status socket, its JSON and the sd_notify status line;
  :mod:`.notify`: sd_notify READY / STATUS / WATCHDOG / STOPPING / RELOADING;
* :mod:`.refusals`: what a start or a reload is refused with (EX_CONFIG);
* :mod:`.transports`, :mod:`.recorder`, :mod:`.commands` (replay).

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

With a saved state that the first data agrees with (the hot start, gyroservice.engine.hot_start,
docs/guide/start.md) the first window goes to RESTORED (the saved heading published, estimated)
while the alignment runs; its solution confirms or replaces it (ALIGNED); a check that fails or
motion drops it (ALIGNING, MOTION).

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
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Coroutine, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..canbus import CanHub
from ..config import heading_floor_warning, load_config
from ..engine.pipeline import Pipeline
from ..errors import EX_OK, EX_SOFTWARE, ConfigError, exit_code, refusal_code
from ..integrity import Integrity, IntegrityRule, heading_aiding_age_s
from ..output.base import Output
from . import notify
from .aiding import AidingReaders
from .input import InputTask
from .outputs import Outputs, integrity_rule
from .preflight import check_startup
from .recorder import aiding_recorder_factory
from .refusals import check_reload, make_pipeline
from .state_keeper import StateKeeper
from .status import StatusServer, start_status_server, status_dict, status_line

if TYPE_CHECKING:
    from .status_http import StatusHttpServer

log = logging.getLogger("gyroservice.daemon")

SHUTDOWN_TIMEOUT_S = 1.0  # tasks get this long (s) to end after cancel()
HANDLED_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
AIDING_TASKS = ("aiding-nmea2000", "aiding-nmea0183")  # gyroservice.daemon.aiding


@dataclass
class ServiceOptions:
    """How the service was started (see :class:`GyroService`); fixed for its lifetime."""

    stop_on_eof: bool = False
    install_signals: bool = True
    status_path: str | None = None
    config_path: str | os.PathLike[str] | None = None
    on_error: Callable[[BaseException], None] | None = None
    on_reload: Callable[[Any], None] | None = None


@dataclass
class ServiceState:
    """What the lifecycle shares between its parts (uvicorn's ``ServerState``): the loop, the
    stop and reload flags, the running tasks, the first unexpected exception and the exit."""

    loop: asyncio.AbstractEventLoop | None = None
    stop: asyncio.Event | None = None
    reload_wanted: asyncio.Event | None = None
    stopping: threading.Event = field(default_factory=threading.Event)  # thread-safe stop (readers)
    tasks: dict[str, asyncio.Task[None]] = field(default_factory=dict)
    exit_code: int = EX_OK
    failure: BaseException | None = None  # the first unexpected exception
    fault_where: str | None = None  # where it was raised (a task name, "status socket", ...)
    reloads: int = 0
    started_monotonic: float = field(default_factory=time.monotonic)  # s
    canbus: CanHub | None = None  # one can.Bus per CAN channel (gyroservice.canbus), made with the outputs
    keeper: Any = None  # the hot start's state file (gyroservice.daemon.state_keeper.StateKeeper)
    #: what serves the status while running: the socket (status.StatusServer) and the page
    #: (status_http.StatusHttpServer, [status.http]); each closed at shutdown
    status_servers: list[Any] = field(default_factory=list)


class GyroService:
    """The asyncio daemon. ``await service.run()`` returns the exit code: 0 after SIGTERM /
    SIGINT / :meth:`request_stop`, 70 after an unexpected exception in any task, 78 when
    the config (or the status socket path) is refused, 75 when another daemon holds the
    status socket.

    The outputs are the ones ``cfg.output`` enables (every registered kind,
    :mod:`gyroservice.output.registry`); ``publisher`` / ``writer0183`` may be injected
    (tests) in place of the ``nmea2000`` / ``nmea0183`` ones. ``stop_on_eof``: a file
    transport ends the service at EOF.
    ``config_path``: the file SIGHUP reloads (default: the one ``cfg`` was loaded from).
    ``on_error(exc)``: called once with the first unexpected exception (the service
    stops with 70 anyway). ``on_reload(cfg)``: called with a new config once applied
    (the CLI re-applies ``[logging]`` there). Raises ConfigError when the driver refuses
    its options (see :func:`~gyroservice.daemon.refusals.make_pipeline`).
    """

    def __init__(
        self,
        cfg: Any,
        *,
        publisher: Output | None = None,
        writer0183: Output | None = None,
        stop_on_eof: bool = False,
        install_signals: bool = True,
        status_socket: str | bool | None = True,
        config_path: str | os.PathLike[str] | None = None,
        on_error: Callable[[BaseException], None] | None = None,
        on_reload: Callable[[Any], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.pipeline: Pipeline = make_pipeline(cfg, on_state=self._state_changed)
        status_path = cfg.status.socket if status_socket is True else (status_socket or None)
        if config_path is None:
            config_path = getattr(cfg, "_source", None)
        self.options = ServiceOptions(
            stop_on_eof, install_signals, status_path, config_path, on_error, on_reload
        )
        self.state = ServiceState(keeper=StateKeeper(cfg))
        self.state.keeper.arm(self.pipeline)  # the hot start's saved state (daemon/state_keeper.py)
        self.input = InputTask(self, self.state.stopping)
        self.outputs = Outputs({"nmea2000": publisher, "nmea0183": writer0183})
        self.aiding: AidingReaders | None = None  # built with the outputs

    # ---------------------------------------------------------------- what the parts read
    @property
    def canbus(self) -> CanHub | None:
        """The daemon's CAN channels (one can.Bus each), once the outputs are built."""
        return self.state.canbus

    @property
    def state_keeper(self) -> StateKeeper:
        """The hot start's state file: read at start, written at good solutions and at stop."""
        keeper: StateKeeper = self.state.keeper
        return keeper

    @property
    def publisher(self) -> Output | None:
        """The NMEA 2000 output, if one runs."""
        return self.outputs.get("nmea2000")

    @property
    def integrity(self) -> Integrity:
        """The verdict every output was last handed."""
        return self.outputs.integrity

    @property
    def connected(self) -> bool:
        """The input is open."""
        return self.input.link.connected

    @property
    def reloads(self) -> int:
        """Configs applied by SIGHUP since start."""
        return self.state.reloads

    @property
    def started_monotonic(self) -> float:
        """``time.monotonic()`` at start, s."""
        return self.state.started_monotonic

    @property
    def exit_code(self) -> int:
        return self.state.exit_code

    @property
    def failure(self) -> BaseException | None:
        """The first unexpected exception, if any."""
        return self.state.failure

    def integrity_rule(self) -> IntegrityRule:
        """The integrity rule of the running config: the one sigma limit, the aiding timeout."""
        return integrity_rule(self.cfg)

    def status_dict(self) -> dict[str, Any]:
        """The status socket's object (:func:`gyroservice.daemon.status.status_dict`)."""
        return status_dict(self)

    def status_line(self) -> str:
        """The sd_notify STATUS= text (:func:`gyroservice.daemon.status.status_line`)."""
        return status_line(self)

    # ---------------------------------------------------------------- the parts' hooks
    def build_outputs(self) -> None:
        """The outputs and the aiding readers of the running config, unless built already
        (ConfigError: an output's table refused)."""
        if (
            self.state.canbus is None
        ):  # one can.Bus per CAN channel: the outputs, the aiding and the input share it
            self.state.canbus = CanHub(self.state.loop)
        self.outputs.build(self.cfg, self.canbus)
        if self.aiding is None:
            self.aiding = AidingReaders(
                self.cfg, lambda: self.pipeline, aiding_recorder_factory(self.cfg), canbus=self.canbus
            )
            self.aiding.on_line = self.outputs.command  # ACK / ACN acknowledge

    def deliver(self) -> None:
        """The current solution and its one integrity verdict to every output; a change of
        verdict worth telling goes to sd_notify."""
        p = self.pipeline
        age_s = self.aiding.age_s() if self.aiding is not None else None
        nav_s = None if p.nav is None or p.last_t_s is None else p.last_t_s - p.nav.t_start_s
        age_s = heading_aiding_age_s(age_s, nav_s)  # on the navigator's clock, as its state is
        stall_s = self.input.stall_s()  # time honesty: no heading as of a freeze (daemon/input.py)
        if self.outputs.judge(self.integrity_rule(), p.state, p.snapshot, age_s, p.state_reason, stall_s):
            notify.status(self.status_line())
        self.outputs.update(p.snapshot.published())  # heading, yaw and rate only in a publishing state
        self.state_keeper.maybe_save(p)

    def publish_heading_now(self, now_s: float) -> None:
        self.outputs.publish_heading_now(now_s)

    def status_changed(self) -> None:
        notify.status(self.status_line())

    def new_session(self) -> None:
        if self.aiding is not None:
            self.aiding.new_session()  # the aiding log follows the raw recording's sessions

    def end_of_input(self) -> None:
        if self.options.stop_on_eof and self.state.stop is not None:
            self.state.stop.set()

    def _state_changed(self, state: str, reason: str) -> None:
        notify.status(self.status_line())

    # ---------------------------------------------------------------- lifecycle
    def request_stop(self) -> None:
        """Thread-safe: ask the service to stop."""
        st = self.state
        st.stopping.set()
        if st.loop is not None and st.stop is not None and not st.loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed in between: it has stopped already
                st.loop.call_soon_threadsafe(st.stop.set)

    async def run(self) -> int:
        """startup -> main_loop -> shutdown; returns the exit code (see the class)."""
        st = self.state
        st.loop = asyncio.get_running_loop()
        st.stop = asyncio.Event()
        st.reload_wanted = asyncio.Event()
        if st.stopping.is_set():
            st.stop.set()
        st.loop.set_exception_handler(self._loop_exception)
        with self._capture_signals(st.loop):
            try:
                await self.startup()
            except Exception as exc:
                code = refusal_code(exc)
                if code is None:
                    self._fail("startup", exc)
                else:
                    log.error("refused to start: %s", exc, extra={"event": "refused", "exit_code": code})
                    st.exit_code = code
            else:
                await self.main_loop()
            finally:
                await self.shutdown()
        return st.exit_code

    async def startup(self) -> None:
        """Serve the status socket, build the outputs, start the tasks, tell systemd READY."""
        warn = heading_floor_warning(self.cfg)
        if warn:
            log.warning(warn)
        # the checks check-config makes, in one function
        check_startup(self.cfg, status_path=self.options.status_path, pipeline=self.pipeline)
        if self.options.status_path:
            server: StatusServer = await start_status_server(
                self.options.status_path,
                self.status_dict,
                on_error=lambda exc: self._fail("status socket", exc),
            )
            self.state.status_servers.append(server)
        if self.cfg.status.http is not None:
            from .status_http import start_status_http  # h11 imported only where the page is on

            host, port = self.cfg.status.http.address
            page: StatusHttpServer = await start_status_http(
                host, port, self.status_dict, on_error=lambda exc: self._fail("status page", exc)
            )
            self.state.status_servers.append(page)
        self.build_outputs()
        self._start_tasks()
        wd = notify.watchdog_interval_s()
        if wd:
            self._spawn(self._watchdog_task(wd), "watchdog")
        notify.ready(self.status_line())
        log.info(
            "started",
            extra={
                "event": "start",
                "driver": self.cfg.input.driver,
                "transport": self.cfg.input.transport,
                "url": self.cfg.input.url,
            },
        )

    async def main_loop(self) -> None:
        """Wait for the stop flag; run a reload (SIGHUP) in between."""
        stop, reload_wanted = self.state.stop, self.state.reload_wanted
        assert stop is not None and reload_wanted is not None
        while not stop.is_set():
            waits = [asyncio.ensure_future(stop.wait()), asyncio.ensure_future(reload_wanted.wait())]
            try:
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for w in waits:
                    w.cancel()
            if reload_wanted.is_set() and not stop.is_set():
                reload_wanted.clear()
                await self.reload()

    async def shutdown(self) -> None:
        """Tell systemd STOPPING, cancel every task, close the socket, input and outputs."""
        st = self.state
        notify.stopping("stopping" if st.failure is None else f"fault: {self._fault_text()}")
        log.info("stopping", extra={"event": "stop", "exit_code": st.exit_code})
        st.stopping.set()
        await self._cancel(list(st.tasks))
        if st.failure is None:  # the solution of a run that failed is not trusted for the next
            self.state_keeper.save_at_stop(self.pipeline)
        while st.status_servers:  # the socket removes its file (only ours), releases the lock
            st.status_servers.pop().close()
        self.input.close()
        self.outputs.close()
        self._close_aiding()
        if self.state.canbus is not None:
            self.state.canbus.close()
            self.state.canbus = None

    def handle_exit(self, sig: int) -> None:
        """A signal: SIGHUP asks for a reload, SIGTERM / SIGINT for the stop."""
        log.info("signal %s received", signal.Signals(sig).name, extra={"event": "signal"})
        flag = self.state.reload_wanted if sig == signal.SIGHUP else self.state.stop
        if flag is not None:
            flag.set()

    # ---------------------------------------------------------------- reload (SIGHUP)
    async def reload(self) -> bool:
        """Re-read ``config_path``. The new config is validated first (load_config, and the
        driver built): a refused one is logged and the running one kept. A good one
        replaces the pipeline, the input and the outputs it built (the alignment starts
        again: the new config may change anything it depends on). ``[status] socket``
        cannot change on a reload. Returns True when the new config was applied."""
        config_path = self.options.config_path
        notify.reloading()
        try:
            if config_path is None:
                raise ConfigError("no config file to reload (the service was started from a config object)")
            new = load_config(config_path)
            check_reload(self.cfg, new, bool(self.options.status_path))
            pipe = make_pipeline(new, on_state=self._state_changed)
            check_startup(new, status_path=None, pipeline=pipe)  # the socket stays ours
        except ConfigError as exc:
            log.error(
                "reload refused, the running config is kept: %s", exc, extra={"event": "reload_refused"}
            )
            notify.ready(self.status_line())
            return False
        log.info("reloading %s", config_path, extra={"event": "reload"})
        await self._cancel(["input", "poll", *AIDING_TASKS])
        self.input.close()
        self.outputs.close(built_only=True)
        self._close_aiding()
        self.state_keeper.save_at_stop(self.pipeline)  # the new pipeline hot-starts from it
        self.state.keeper = StateKeeper(new)
        self.state.keeper.arm(pipe)
        self.cfg, self.pipeline = new, pipe
        self.input.link.reset()
        self.build_outputs()
        self._start_tasks()
        self.state.reloads += 1
        if self.options.on_reload is not None:
            self.options.on_reload(new)
        notify.ready(self.status_line())
        log.info("reloaded %s", config_path, extra={"event": "reloaded"})
        return True

    def poll_task(self) -> Coroutine[Any, Any, None]:
        """The outputs' poll task with the running config's reopen backoff, ticking the
        input's rate and silence watch."""
        inp = self.cfg.input
        return self.outputs.poll_task(inp.reconnect_initial_s, inp.reconnect_max_s, self._tick)

    def _tick(self, now_s: float) -> None:
        """The poll task's round: the input's watches, then the alerts (daemon/alerts.py)."""
        self.input.tick(now_s)
        self.outputs.alerts.tick(self, self.outputs.integrity, now_s)

    def _start_tasks(self) -> None:
        self._spawn(self.input.run(), "input")
        self._spawn(self.poll_task(), "poll")
        if self.aiding is not None:
            for name, coro in self.aiding.tasks().items():
                self._spawn(coro, name)

    def _close_aiding(self) -> None:
        aiding, self.aiding = self.aiding, None
        if aiding is not None:
            aiding.close()

    async def _watchdog_task(self, period_s: float) -> None:
        while self.state.failure is None:  # after a fault: no more pings (systemd's watchdog fires)
            notify.watchdog()
            await asyncio.sleep(period_s)

    # ---------------------------------------------------------------- supervision
    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = asyncio.create_task(coro, name=name)
        self.state.tasks[name] = task
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[None]) -> None:
        tasks = self.state.tasks
        if tasks.get(task.get_name()) is task:
            del tasks[task.get_name()]
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self._fail(f"task {task.get_name()}", exc)

    def _loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        """Exceptions asyncio would only log (callbacks, status client handlers): fatal too."""
        exc = context.get("exception")
        if exc is None or isinstance(exc, asyncio.CancelledError):
            loop.default_exception_handler(context)
            return
        self._fail(context.get("message") or "event loop", exc)

    def _fail(self, where: str, exc: BaseException) -> None:
        """An unexpected exception: log its traceback now, stop pinging the watchdog, stop
        with EX_SOFTWARE. Only the first one sets the exit; later ones are logged."""
        st = self.state
        if st.failure is not None:
            log.error("also failed in %s: %r", where, exc, exc_info=exc)
            return
        st.failure, st.exit_code, st.fault_where = exc, EX_SOFTWARE, where
        log.critical(
            "unexpected exception in %s: %s: %s; exiting with %d (EX_SOFTWARE)",
            where,
            type(exc).__name__,
            exc,
            EX_SOFTWARE,
            exc_info=exc,
            extra={"event": "crash", "where": where},
        )
        notify.status(f"fault: {self._fault_text()}")
        if self.options.on_error is not None:
            try:
                self.options.on_error(exc)
            except Exception:  # pragma: no cover - the hook must not mask the failure
                log.exception("error hook failed")
        if st.stop is not None:
            st.stop.set()

    def _fault_text(self) -> str:
        exc = self.state.failure
        return f"{self.state.fault_where}: {type(exc).__name__}: {exc}"

    async def _cancel(self, names: list[str]) -> None:
        tasks = [self.state.tasks[n] for n in names if n in self.state.tasks]
        for t in tasks:
            t.cancel()
        if tasks:
            _, pending = await asyncio.wait(tasks, timeout=SHUTDOWN_TIMEOUT_S)
            for t in pending:
                log.error("task %s did not end within %.1f s", t.get_name(), SHUTDOWN_TIMEOUT_S)

    @contextlib.contextmanager
    def _capture_signals(self, loop: asyncio.AbstractEventLoop) -> Iterator[None]:
        """SIGTERM / SIGINT stop, SIGHUP reloads, while the service runs; the previous
        handlers are restored afterwards (so an embedding program gets its own back)."""
        installed = []
        if self.options.install_signals:
            for sig in HANDLED_SIGNALS:
                previous = signal.getsignal(sig)
                try:
                    loop.add_signal_handler(sig, self.handle_exit, sig)
                except (NotImplementedError, RuntimeError, ValueError):  # pragma: no cover
                    continue
                installed.append((sig, previous))
        try:
            yield
        finally:
            for sig, previous in installed:
                loop.remove_signal_handler(sig)
                if previous is not None:
                    signal.signal(sig, previous)


def run_service(cfg: Any, **kwargs: Any) -> int:
    """Blocking entry point: run the daemon until SIGTERM/SIGINT; returns the exit code
    (70 after an unexpected exception, 78 when the config is refused; see GyroService)."""
    try:
        service = GyroService(cfg, **kwargs)
    except ConfigError as exc:
        code = exit_code(exc)
        log.error("refused to start: %s", exc, extra={"event": "refused", "exit_code": code})
        return code
    except Exception as exc:  # a bug while building the pipeline
        log.critical(
            "unexpected exception at start-up: %s: %s; exiting with %d (EX_SOFTWARE)",
            type(exc).__name__,
            exc,
            EX_SOFTWARE,
            exc_info=exc,
            extra={"event": "crash"},
        )
        return EX_SOFTWARE
    return asyncio.run(service.run())


__all__ = ["GyroService", "ServiceOptions", "ServiceState", "run_service"]
