"""Publishers driven by the daemon: NMEA 2000 on a python-can bus, NMEA 0183 on serial.

Both are polled: the daemon calls ``update(...)`` with the latest solution whenever it has
one and ``poll(now_s)`` frequently (every 10 ms or so, ``now_s`` monotonic seconds); poll
sends whatever is due. I/O errors are caught, counted and logged once per burst so the
daemon keeps running; ``reopen()`` recreates the port after failures.

Validity rules (shared by both outputs):
* heading (and 127257 yaw) is sent only while the :class:`~gyroservice.integrity.Integrity`
  handed with the snapshot lets it out (valid or estimated); otherwise the n/a value (0xFFFF
  on NMEA 2000, empty field + V on 0183). The outputs never judge the heading themselves;
* rate of turn, pitch and roll are sent whenever finite and the state is not ``FAULT``;
* everything goes n/a when the last ``update()`` is older than ``stale_after_s``.

Both satisfy :class:`gyroservice.output.base.Output`; they are registered by config section
in :mod:`gyroservice.output.registry`.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import math
import os
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import serial

from ..file_rotation import SizeBudget
from ..integrity import INVALID, Integrity
from ..snapshot import Snapshot
from ..state import DaemonState
from ..wire import nmea0183
from ..wire import nmea2000 as n2k
from ..wire.nmea2000 import CanFrame, IsoName
from ..wire.nmea2000_aiding import AIDING_PGNS
from .address import AddressClaimer, ClaimState
from .candump import CandumpWriter
from .n2k_management import ProductInfo, RequestResponder

if TYPE_CHECKING:  # python-can is imported with the first bus (replay --out has none)
    import can

    from ..canbus import CanHub, CanTap

_logger = logging.getLogger(__name__)

DEFAULT_SOURCE_ADDRESS = 35
DEFAULT_BITRATE_BPS = 250_000
FIX_PERIOD_S = 0.1  # 127250 + 127251
ATTITUDE_PERIOD_S = 1.0  # 127257
STATUS_PERIOD_S = 1.0  # proprietary status
HEARTBEAT_PERIOD_S = 60.0  # 126993
STALE_AFTER_S = 1.0
SEND_TIMEOUT_S = 0.005
WRITE_TIMEOUT_S = 0.5  # serial: bounded, so a stuck port cannot block the daemon for long
MAX_RX_PER_POLL = 500
RX_QUEUE_FRAMES = 4096  # received frames waiting for a poll at most (claims, requests, others' traffic)
_EPS_S = 1e-9

DEFAULT_PRIORITIES: dict[int, int] = {
    n2k.PGN_VESSEL_HEADING: n2k.PRIORITY_VESSEL_HEADING,
    n2k.PGN_RATE_OF_TURN: n2k.PRIORITY_RATE_OF_TURN,
    n2k.PGN_ATTITUDE: n2k.PRIORITY_ATTITUDE,
    n2k.PGN_ISO_ADDRESS_CLAIM: n2k.PRIORITY_ISO,
    n2k.PGN_HEARTBEAT: n2k.PRIORITY_HEARTBEAT,
    n2k.PGN_GYRO_STATUS: n2k.PRIORITY_GYRO_STATUS,
}


PRIORITY_NAMES: dict[str, int] = {  # config-style keys accepted in ``priorities``
    "heading": n2k.PGN_VESSEL_HEADING,
    "rate": n2k.PGN_RATE_OF_TURN,
    "attitude": n2k.PGN_ATTITUDE,
    "address_claim": n2k.PGN_ISO_ADDRESS_CLAIM,
    "heartbeat": n2k.PGN_HEARTBEAT,
}


def _priority_table(priorities: Mapping[int | str, int] | None, status_pgn: int) -> dict[int, int]:
    table = {**DEFAULT_PRIORITIES}
    table.setdefault(status_pgn, n2k.PRIORITY_GYRO_STATUS)
    names = {**PRIORITY_NAMES, "status": status_pgn}
    for key, prio in (priorities or {}).items():
        pgn = names[key] if isinstance(key, str) else int(key)
        if not 0 <= int(prio) <= 7:
            raise ValueError(f"priority {prio} for {key} not in 0..7")
        table[pgn] = int(prio)
    return table


MACHINE_ID_PATHS = ("/etc/machine-id", "/var/lib/dbus/machine-id")
#: application id for the machine-id hash (any fixed 128-bit value; like systemd's
#: sd_id128_get_machine_app_specific, the machine id itself is never put on the bus)
_UNIQUE_NUMBER_APP_ID = bytes.fromhex("5f1c2e0a9b3d4c7e8a61f0d2b4c69e13")


def default_unique_number(machine_id_paths: tuple[str, ...] = MACHINE_ID_PATHS) -> int:
    """21-bit NAME unique number, stable per installation: HMAC-SHA256 of a fixed
    application id keyed with /etc/machine-id (systemd's app-specific id scheme). Two
    containers cloned from one image with one MAC still differ once each has its own
    machine id. Falls back to the MAC address (``uuid.getnode()``) without a machine id."""
    for path in machine_id_paths:
        try:
            with open(path, "rb") as f:
                machine_id = f.read(64).strip()
        except OSError:
            continue
        if machine_id:
            digest = hmac.new(machine_id, _UNIQUE_NUMBER_APP_ID, hashlib.sha256).digest()
            return int.from_bytes(digest[:4], "little") & 0x1FFFFF
    return uuid.getnode() & 0x1FFFFF


def name_from_config(n2k_cfg: Any) -> IsoName:
    """The NAME to claim for an ``[output.nmea2000]`` table (device/system instances,
    manufacturer code, unique number; None = :func:`default_unique_number`)."""
    unique = n2k_cfg.unique_number
    return IsoName(
        unique_number=default_unique_number() if unique is None else unique,
        manufacturer_code=n2k_cfg.manufacturer_code,
        device_instance_lower=n2k_cfg.device_instance_lower,
        device_instance_upper=n2k_cfg.device_instance_upper,
        system_instance=n2k_cfg.system_instance,
    )


def product_from_config(cfg: Any) -> ProductInfo:
    """126996 of a whole config: the IMU behind the heading is what a chartplotter's
    device list should show (sensor profile and input driver)."""
    return ProductInfo(model_version=f"{cfg.sensor_profile.name} ({cfg.input.driver})")


def publisher_from_config(
    cfg: Any,
    *,
    to_file: str | os.PathLike[str] | None = None,
    wall_clock: Callable[[], float] = time.time,
    canbus: CanHub | None = None,
) -> Nmea2000Publisher:
    """The publisher ``cfg.output.nmea2000`` describes, with the product information of
    ``cfg``. ``to_file``: no bus; every frame goes to this candump -L file only, named as
    on the configured channel (``gyroservice replay --out``). ``canbus``: the daemon's
    channels (the bus is shared with the aiding reader and a CAN IMU on the same channel)."""
    n = cfg.output.nmea2000
    if to_file is not None:
        iface, log, budget, append = None, to_file, None, None
    else:
        iface, log, budget, append = n.interface, n.log, n.log_budget, n.append
    # the aiding reader listens on this bus (126464's Receive list)
    receive: tuple[int, ...] = AIDING_PGNS if cfg.aiding.nmea2000.enabled else ()
    return Nmea2000Publisher(
        n.channel,
        iface,
        n.bitrate,
        source_address=n.source_address,
        name=name_from_config(n),
        priorities=n.priorities.model_dump(),
        log=log,
        log_budget=budget,
        log_append=append,
        wall_clock=wall_clock,
        product=product_from_config(cfg),
        receive_pgns=receive,
        canbus=canbus,
        heave=n.heave,
    )


def poll_delay_s(outputs: Iterable[Any], now_s: float, max_delay_s: float) -> float:
    """How long the daemon's poll loop may sleep: until the earliest time any of
    ``outputs`` (publishers / writers, None skipped) has something due, at most
    ``max_delay_s``. Sleeping to absolute due times, not a fixed period, keeps 127250/127251
    on their 100 ms grid instead of the poll period plus the loop's own run time."""
    due = [o.next_due_s() for o in outputs if o is not None and hasattr(o, "next_due_s")]
    if any(d is None for d in due):  # something wants the next poll at once
        return 0.0
    return min(max_delay_s, max(0.0, min(due, default=math.inf) - now_s))


class _Periodic:
    """Drift-free schedule: due at first call, then every ``period_s``; resynchronises
    if it falls more than one period behind."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.next_s: float | None = None

    def due(self, now_s: float) -> bool:
        if self.next_s is not None and now_s + _EPS_S < self.next_s:
            return False
        if self.next_s is None or now_s - self.next_s > self.period_s:
            self.next_s = now_s + self.period_s
        else:
            self.next_s += self.period_s
        return True


class _Gate:
    """Validity bookkeeping (see module docstring): the last state and integrity handed in,
    and when a poll first saw them."""

    def __init__(self, stale_after_s: float) -> None:
        self.stale_after_s = stale_after_s
        self.state: DaemonState | None = None
        self.integrity: Integrity = INVALID
        self.updated_s: float | None = None
        self._pending = False

    def observe(self, state: DaemonState | None, integrity: Integrity) -> None:
        if state is not None and not isinstance(state, DaemonState):
            raise TypeError(f"state must be a DaemonState or None (got {state!r})")
        if not isinstance(integrity, Integrity):
            raise TypeError(f"integrity must be an Integrity (got {integrity!r})")
        self._pending = True
        self.state = state
        self.integrity = integrity

    def tick(self, now_s: float) -> None:
        """An update is timestamped by the first poll that sees it."""
        if self._pending:
            self.updated_s = now_s
            self._pending = False

    def fresh(self, now_s: float) -> bool:
        return self.updated_s is not None and now_s - self.updated_s <= self.stale_after_s

    def heading_ok(self, now_s: float) -> bool:
        return self.fresh(now_s) and self.integrity.heading_out

    def data_ok(self, now_s: float) -> bool:
        return self.fresh(now_s) and self.state is not DaemonState.FAULT


class _ErrorBurst:
    """Counts failures; logs the first of a burst and the recovery."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.count = 0
        self.in_burst = 0

    def fail(self, exc: BaseException | str) -> None:
        self.count += 1
        if not self.in_burst:
            _logger.warning("%s failed: %s (further failures suppressed until recovery)", self.what, exc)
        self.in_burst += 1

    def ok(self) -> None:
        if self.in_burst:
            _logger.info("%s recovered after %d failures", self.what, self.in_burst)
            self.in_burst = 0


class Nmea2000Publisher:
    """Sends 127250/127251 (100 ms), 127257 (1 s), status (1 s) and heartbeat (60 s) after
    claiming a source address; answers ISO Requests (60928, 126996, 126464, our periodic
    PGNs; NAK for others addressed to us).

    ``priorities`` maps a PGN or a name ("heading", "rate", "attitude", "status",
    "heartbeat", "address_claim") to 0..7; unspecified ones keep the defaults.
    ``product``: what 126996 Product Information says (default: :class:`ProductInfo`; an
    empty serial code becomes the NAME's unique number in hex); requests are answered as
    :mod:`.n2k_management` describes. ``receive_pgns``: PGNs other parts of the daemon
    receive on this bus (the NMEA 2000 aiding reader's), listed in 126464's Receive list
    with the ones the publisher itself takes (59904, 60928).
    ``log`` = path of a candump -L file receiving every frame sent (interface = channel),
    flushed after every poll that sent something. ``interface=None``: no bus at all, the
    frames go to ``log`` only (``gyroservice replay --out``), flushed when the buffer fills
    and at :meth:`close`. ``bus_kwargs`` are passed on to ``can.Bus``. ``canbus``: the
    :class:`~gyroservice.canbus.CanHub` whose bus for ``channel`` it shares with the daemon's
    other users of the channel (None: a bus of its own). ``log_append``: the log's rule for
    files gyroservice did not create (:class:`~gyroservice.output.candump.CandumpWriter`).
    """

    def __init__(
        self,
        channel: str = "can0",
        interface: str | None = "socketcan",
        bitrate: int = DEFAULT_BITRATE_BPS,
        *,
        source_address: int = DEFAULT_SOURCE_ADDRESS,
        name: IsoName | None = None,
        priorities: Mapping[int | str, int] | None = None,
        log: str | os.PathLike[str] | None = None,
        log_budget: SizeBudget | None = None,
        log_append: bool | None = None,
        status_pgn: int = n2k.PGN_GYRO_STATUS,
        stale_after_s: float = STALE_AFTER_S,
        send_timeout_s: float = SEND_TIMEOUT_S,
        wall_clock: Callable[[], float] = time.time,
        bus_kwargs: Mapping[str, object] | None = None,
        product: ProductInfo | None = None,
        receive_pgns: Iterable[int] = (),
        canbus: CanHub | None = None,
        heave: bool = False,
    ) -> None:
        if interface is None and log is None:
            raise ValueError("a publisher without a bus (interface=None) needs a log path")
        self.channel = channel
        self.label = f"NMEA 2000 bus {channel}"
        self.interface = interface
        self.bitrate = bitrate
        self.name = name or IsoName(unique_number=default_unique_number())
        self.priorities = _priority_table(priorities, status_pgn)
        self.priorities.setdefault(n2k.PGN_HEAVE, n2k.PRIORITY_HEAVE)
        #: 127252 Heave with every 127250 (the snapshot's motion; not available without one)
        self.heave = bool(heave)
        self.status_pgn = status_pgn
        self.send_timeout_s = send_timeout_s
        self._wall_clock = wall_clock
        self._now_s = 0.0
        self.claimer = AddressClaimer(
            self.name,
            source_address,
            clock=lambda: self._now_s,
            priority=self.priorities[n2k.PGN_ISO_ADDRESS_CLAIM],
        )
        self._gate = _Gate(stale_after_s)
        self._fix = Snapshot()
        self._sid = n2k.SID_MAX  # first fix gets SID 0
        self._heartbeat_seq = n2k.SID_MAX
        #: whether the equipment is at fault besides the FAULT state (the heartbeat's
        #: equipment status: the sensor-fault alert, daemon/alerts.py); None: the state alone
        self.equipment_fault: Callable[[], bool] | None = None
        #: more frames at each send, given the poll's time and our address (the alert PGNs;
        #: whoever sets it lists their PGNs in 126464 with :meth:`announce`)
        self.extra_frames: Callable[[float, int], list[CanFrame]] | None = None
        self._started = False
        self._idle_until_s = -math.inf
        self._sched = {
            "fix": _Periodic(FIX_PERIOD_S),
            "attitude": _Periodic(ATTITUDE_PERIOD_S),
            "status": _Periodic(STATUS_PERIOD_S),
            "heartbeat": _Periodic(HEARTBEAT_PERIOD_S),
        }
        product = product or ProductInfo()
        if not product.serial_code:
            product = replace(product, serial_code=f"{self.name.unique_number:06X}")
        self._responder = RequestResponder(
            product,
            transmit_pgns=[
                n2k.PGN_ISO_ADDRESS_CLAIM,
                n2k.PGN_HEARTBEAT,
                n2k.PGN_VESSEL_HEADING,
                n2k.PGN_RATE_OF_TURN,
                n2k.PGN_ATTITUDE,
                *([n2k.PGN_HEAVE] if heave else []),
                status_pgn,
            ],
            receive_pgns=[n2k.PGN_ISO_REQUEST, n2k.PGN_ISO_ADDRESS_CLAIM, *receive_pgns],
            priority=self.priorities[n2k.PGN_ISO_ADDRESS_CLAIM],
        )
        self.send_errors = _ErrorBurst(f"CAN send on {channel}")
        self.recv_errors = _ErrorBurst(f"CAN receive on {channel}")
        self.log_errors = _ErrorBurst("candump log write")
        self.frames_sent = 0
        self._log = (
            CandumpWriter(log, channel, budget=log_budget, autoflush=False, append=log_append)
            if log is not None
            else None
        )
        self._tap: CanTap | None = None
        if interface is not None:
            from ..canbus import CanHub

            hub = canbus if canbus is not None else CanHub()
            self._tap = hub.attach(
                interface,
                channel,
                bitrate,
                name="NMEA 2000 publisher",
                max_frames=RX_QUEUE_FRAMES,
                bus_kwargs=bus_kwargs,
            )
        self._open_bus()

    # -- bus lifecycle -------------------------------------------------------------------
    @property
    def _bus(self) -> can.BusABC | None:
        """The (shared) bus frames are sent on; None while it is not open."""
        return self._tap.bus if self._tap is not None and not self._tap.closed else None

    def _open_bus(self) -> bool:
        if self._tap is None:  # log only
            return True
        if self._tap.closed:
            return False
        import can

        try:
            self._tap.open()
        except can.CanInterfaceNotImplementedError:
            raise  # configuration error, not a transient failure
        except (can.CanError, OSError) as exc:
            _logger.warning("cannot open CAN %s/%s: %s", self.interface, self.channel, exc)
            return False
        return True

    def _shutdown_bus(self) -> None:
        if self._tap is not None:
            self._tap.close()  # the last user of the channel shuts its bus down

    def reopen(self) -> bool:
        """Reopen the bus (daemon calls this with backoff after failures): a bus shared with
        other users is reopened only when it failed (their socket is kept otherwise); the
        address is claimed again on the next poll. Returns True when the bus is open."""
        self._started = False
        self._idle_until_s = -math.inf
        if self._tap is None:
            return True
        if self._tap.closed:
            return False
        return self._tap.reopen()

    def close(self) -> None:
        self._shutdown_bus()
        if self._log is not None:
            self._log.close()

    def __enter__(self) -> Nmea2000Publisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- status --------------------------------------------------------------------------
    @property
    def bus_open(self) -> bool:
        return self._bus is not None or self.interface is None

    @property
    def source_address(self) -> int:
        return self.claimer.address

    @property
    def claim_state(self) -> ClaimState:
        return self.claimer.state

    @property
    def failed_sends(self) -> int:
        return self.send_errors.count

    @property
    def in_failure(self) -> bool:
        """True while the latest send attempt failed or the bus failed receiving (daemon: time
        to back off / reopen)."""
        failed_rx = self._tap is not None and self._tap.failed is not None
        return bool(self.send_errors.in_burst) or not self.bus_open or failed_rx

    # -- daemon API ----------------------------------------------------------------------
    def start(self, now_s: float) -> None:
        """Begin the address claim (poll() does this by itself on its first call)."""
        self._now_s = now_s
        self._started = True
        self._send_all(self.claimer.start(now_s))

    def announce(self, pgns: list[int]) -> None:
        """List ``pgns`` in our 126464 (transmit) answer: PGNs sent through :attr:`extra_frames`."""
        self._responder.announce(pgns)

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        """Store the latest solution and its integrity verdict (sent at the next due
        :meth:`poll`; the heading only while ``integrity`` lets it out)."""
        self._gate.observe(snapshot.state, integrity)
        self._fix = snapshot

    def idle_until_s(self) -> float:
        """Time before which :meth:`poll` can only time-stamp updates, never send: with no
        bus nothing can arrive, so once the address is claimed only the schedules matter.
        ``-inf`` when that cannot be promised (a bus is open, or the claim is not done).
        ``replay --out`` skips the polls before it; the frames are the same."""
        return self._idle_until_s

    def _update_idle_until(self) -> None:
        self._idle_until_s = -math.inf
        if self._tap is None and self._started and self.claimer.can_send:  # no bus (interface None)
            s = self._sched
            fix, att = s["fix"].next_s, s["attitude"].next_s
            status, beat = s["status"].next_s, s["heartbeat"].next_s
            if fix is not None and att is not None and status is not None and beat is not None:
                self._idle_until_s = min(fix, att, status, beat) - _EPS_S

    def next_due_s(self) -> float | None:
        """Monotonic time of the next scheduled send (127250/127251, 127257, status,
        heartbeat) or the end of the address-claim settle time; None = poll now."""
        if not self._started:
            return None
        if self.claimer.state is ClaimState.CLAIMING:
            return self.claimer.settle_until_s()
        if not self.claimer.can_send:
            return math.inf
        nexts = [p.next_s for p in self._sched.values()]
        due = [t for t in nexts if t is not None]
        return None if len(due) < len(nexts) else min(due)

    def send_fix_now(self) -> None:
        """Make 127250/127251 due at the next :meth:`poll` (then every 100 ms from there):
        the daemon calls this when a heading has just become available."""
        self._sched["fix"].next_s = None
        self._idle_until_s = -math.inf

    def poll(self, now_s: float) -> int:
        """Handle received frames, advance the claim, send what is due. Returns frames sent."""
        self._now_s = now_s
        sent_before = self.frames_sent
        if not self._started:
            self.start(now_s)
        if self._tap is not None:  # nothing to receive without a bus
            self._receive(now_s)
        self.claimer.poll(now_s)
        self._gate.tick(now_s)
        if self.claimer.can_send:
            self._send_all(self._due_frames(now_s))
        self._update_idle_until()
        sent = self.frames_sent - sent_before
        # the log is flushed per poll for whoever tails it next to a bus; without a bus
        # (replay --out) the file is the output and is flushed when full and at close
        if sent and self._log is not None and self.interface is not None:
            try:
                self._log.flush()
            except OSError as exc:
                self.log_errors.fail(exc)
        return sent

    # -- internals -----------------------------------------------------------------------
    def _receive(self, now_s: float) -> None:
        tap = self._tap
        if tap is None or self._bus is None:
            return
        msg = None
        for _ in range(MAX_RX_PER_POLL):
            msg = tap.recv_nowait()
            if msg is None:
                break
            if msg.is_extended_id and not msg.is_error_frame and not msg.is_remote_frame:
                data = bytes(msg.data)
                self._send_all(self.claimer.on_frame(msg.arbitration_id, data, now_s))
                request = n2k.decode_iso_request(msg.arbitration_id, data)
                if request is not None:
                    self._on_request(request)
        exc = tap.take_error()  # the receive errors the hub reported since the last poll
        if exc is not None:
            self.recv_errors.fail(exc)
        elif msg is None:
            self.recv_errors.ok()

    def _on_request(self, req: n2k.IsoRequest) -> None:
        """An ISO Request to us or to all (60928 is the claimer's): a periodic PGN of ours
        goes out at this poll (its schedule continues from there), 126996 / 126464 are
        answered, anything else addressed to us gets a NAK."""
        sa = self.claimer.address
        if (
            req.requested_pgn == n2k.PGN_ISO_ADDRESS_CLAIM
            or not self.claimer.can_send
            or req.destination not in (n2k.ADDRESS_GLOBAL, sa)
        ):
            return
        periodic = {
            n2k.PGN_VESSEL_HEADING: "fix",
            n2k.PGN_RATE_OF_TURN: "fix",
            **({n2k.PGN_HEAVE: "fix"} if self.heave else {}),
            n2k.PGN_ATTITUDE: "attitude",
            self.status_pgn: "status",
            n2k.PGN_HEARTBEAT: "heartbeat",
        }.get(req.requested_pgn)
        if periodic is not None:
            self._sched[periodic].next_s = None
            self._idle_until_s = -math.inf
            return
        self._send_all(
            self._responder.respond(req.requested_pgn, req.source, req.destination == n2k.ADDRESS_GLOBAL, sa)
        )

    def _due_frames(self, now_s: float) -> list[CanFrame]:
        fix, gate, sa, pri = self._fix, self._gate, self.claimer.address, self.priorities
        fresh = gate.fresh(now_s)  # gate.heading_ok and gate.data_ok, the freshness taken once
        heading_ok = fresh and gate.integrity.heading_out
        data_ok = fresh and gate.state is not DaemonState.FAULT
        frames: list[CanFrame] = []
        if self._sched["fix"].due(now_s):
            self._sid = n2k.next_sid(self._sid)
            frames.append(
                n2k.encode_vessel_heading(
                    self._sid,
                    fix.heading_rad if heading_ok else None,
                    sa,
                    priority=pri[n2k.PGN_VESSEL_HEADING],
                )
            )
            frames.append(
                n2k.encode_rate_of_turn(
                    self._sid, fix.rate_rad_s if data_ok else None, sa, priority=pri[n2k.PGN_RATE_OF_TURN]
                )
            )
            if self.heave:
                motion = fix.motion if data_ok else None
                frames.append(
                    n2k.encode_heave(
                        self._sid, None if motion is None else motion.heave_m, sa, priority=pri[n2k.PGN_HEAVE]
                    )
                )
        if self._sched["attitude"].due(now_s):
            frames.append(
                n2k.encode_attitude(
                    self._sid,
                    fix.yaw_rad if heading_ok else None,
                    fix.pitch_rad if data_ok else None,
                    fix.roll_rad if data_ok else None,
                    sa,
                    priority=pri[n2k.PGN_ATTITUDE],
                )
            )
        if self._sched["status"].due(now_s):
            frames.append(
                n2k.encode_gyro_status(
                    gate.state if fresh else None,
                    fix.progress_pct if fresh else None,
                    fix.sigma_rad if fresh else None,
                    sa,
                    sid=self._sid,
                    manufacturer_code=self.name.manufacturer_code,
                    industry_group=self.name.industry_group,
                    pgn=self.status_pgn,
                    priority=pri[self.status_pgn],
                )
            )
        if self._sched["heartbeat"].due(now_s):
            self._heartbeat_seq = n2k.next_sid(self._heartbeat_seq)
            fault = gate.state is DaemonState.FAULT or (
                self.equipment_fault is not None and self.equipment_fault()
            )
            status = n2k.EQUIPMENT_FAULT if fault else n2k.EQUIPMENT_OPERATIONAL
            frames.append(
                n2k.encode_heartbeat(
                    self._heartbeat_seq,
                    sa,
                    interval_s=HEARTBEAT_PERIOD_S,
                    equipment_status=status,
                    priority=pri[n2k.PGN_HEARTBEAT],
                )
            )
        if self.extra_frames is not None:
            frames += self.extra_frames(now_s, sa)
        return frames

    def _send_all(self, frames: list[CanFrame]) -> None:
        if self._tap is None:  # no bus (replay --out): every frame is sent to the log alone
            self.frames_sent += len(frames)
            if self._log is not None and frames:
                clock = self._wall_clock
                lines = [(f.arbitration_id, f.data, clock()) for f in frames]
                try:
                    self._log.write_data_frames(lines)
                    self.log_errors.ok()
                except OSError:  # frame by frame, each failure counted as a lone frame's would be
                    self._log_lines(lines)
            return
        for frame in frames:
            self._send(frame)

    def _send(self, frame: CanFrame) -> bool:
        if self._bus is not None:
            import can

            try:
                self._bus.send(n2k.to_can_message(frame, channel=self.channel), timeout=self.send_timeout_s)
            except (can.CanError, OSError) as exc:
                self.send_errors.fail(exc)
                return False
            self.send_errors.ok()
        elif self.interface is not None:
            self.send_errors.fail("bus not open")
            return False
        self.frames_sent += 1
        if self._log is not None:
            self._log_lines([(frame.arbitration_id, frame.data, self._wall_clock())])
        return True

    def _log_lines(self, lines: list[tuple[int, bytes, float]]) -> None:
        assert self._log is not None
        for arbitration_id, data, timestamp_s in lines:
            try:
                self._log.write_data(arbitration_id, data, timestamp_s)
                self.log_errors.ok()
            except OSError as exc:
                self.log_errors.fail(exc)


class Nmea0183Writer:
    """Writes ``$HETHS``, ``$HEHDT``, ``$HEROT`` at ``rate_hz`` to a pyserial URL
    (``/dev/ttyUSB0``, ``loop://``, ``socket://host:port`` ...) or, with the
    ``serial_factory`` of :func:`gyroservice.output.nmea0183_net.port_factory`, to UDP, a TCP
    server or a file (one ``write`` of the whole block per due time)."""

    def __init__(
        self,
        url: str,
        baudrate: int = 4800,
        *,
        rate_hz: float = 5.0,
        talker: str = nmea0183.TALKER_GYRO,
        heading_decimals: int = nmea0183.HEADING_DECIMALS_DEFAULT,
        stale_after_s: float = STALE_AFTER_S,
        write_timeout_s: float = WRITE_TIMEOUT_S,
        serial_factory: Callable[..., serial.SerialBase] = serial.serial_for_url,
        sentences: tuple[str, ...] | list[str] = ("THS", "HDT", "ROT"),
        utc_clock: Callable[[], float] = time.time,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self.sentence_names = tuple(sentences)
        self._utc_clock = utc_clock
        self._snapshot: Snapshot | None = None
        serial_line = serial_factory is serial.serial_for_url  # not a network or file port
        if serial_line and rate_hz * nmea0183.cycle_bits(talker, heading_decimals, sentences) > baudrate:
            _logger.warning(
                "NMEA 0183: %.1f Hz of %s may exceed %d Bd", rate_hz, "/".join(sentences), baudrate
            )
        self.url = url
        self.label = f"NMEA 0183 port {url}"
        self.baudrate = baudrate
        self.talker = talker
        self.heading_decimals = heading_decimals
        self.write_timeout_s = write_timeout_s
        self._serial_factory = serial_factory
        self._period = _Periodic(1.0 / rate_hz)
        self._gate = _Gate(stale_after_s)
        self._heading: float | None = None
        self._rate: float | None = None
        self.write_errors = _ErrorBurst(f"NMEA 0183 write to {url}")
        self.bytes_written = 0
        #: more sentences for the block, given the poll's time (the alerts: daemon/alerts.py)
        self.extra: Callable[[float], str] | None = None
        self._port: serial.SerialBase | None = None
        self._open()

    def _open(self) -> bool:
        try:
            self._port = self._serial_factory(
                self.url, baudrate=self.baudrate, timeout=0, write_timeout=self.write_timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            _logger.warning("cannot open %s: %s", self.url, exc)
            self._port = None
            return False
        return True

    def reopen(self) -> bool:
        self.close()
        return self._open()

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._port.close()
            self._port = None

    @property
    def port(self) -> serial.SerialBase | None:
        return self._port

    @property
    def in_failure(self) -> bool:
        return bool(self.write_errors.in_burst) or self._port is None

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        """Latest heading (rad) and rate (rad/s) of ``snapshot`` with its integrity verdict:
        THS mode A (valid), E (estimated) or V with HDT empty (invalid)."""
        self._gate.observe(snapshot.state, integrity)
        self._heading, self._rate = snapshot.heading_rad, snapshot.rate_rad_s
        self._snapshot = snapshot

    def sentences(self, now_s: float) -> str:
        """The block of the configured sentences (THS, HDT, ROT, PASHR) that would be written now."""
        heading_ok = self._gate.heading_ok(now_s)
        data_ok = self._gate.data_ok(now_s)
        heading = self._heading if heading_ok else None
        rate = self._rate if data_ok else None
        out = []
        for name in self.sentence_names:
            if name == "THS":
                out.append(
                    nmea0183.ths(heading, self.talker, self.heading_decimals, self._gate.integrity.estimated)
                )
            elif name == "HDT":
                out.append(nmea0183.hdt(heading, self.talker, self.heading_decimals))
            elif name == "ROT":
                out.append(nmea0183.rot(rate, self.talker))
            elif name == "PASHR":
                out.append(self._pashr(heading, data_ok))
        return "".join(out)

    def _pashr(self, heading: float | None, data_ok: bool) -> str:
        """PASHR of the latest snapshot (empty attitude fields when stale; the IMU flag 0
        then; heave empty until the heave filter runs)."""
        snap = self._snapshot if data_ok else None
        motion = None if snap is None else snap.motion
        return nmea0183.pashr(
            self._utc_clock(),
            heading,
            None if snap is None else snap.roll_rad,
            None if snap is None else snap.pitch_rad,
            None if motion is None else motion.heave_m,
            heading_sigma_rad=None if heading is None or snap is None else snap.sigma_rad,
            aided=False,  # the aiding flag claims GNSS aiding of the attitude: not claimed
            imu_ok=snap is not None,
        )

    def payload(self, now_s: float) -> bytes:
        """The bytes of the block due now: :meth:`sentences` and the ``extra`` ones."""
        text = self.sentences(now_s)
        if self.extra is not None:
            text += self.extra(now_s)
        return text.encode("ascii")

    def next_due_s(self) -> float | None:
        """Monotonic time the next sentence block is due (None = at the next poll)."""
        return self._period.next_s

    @property
    def line_period_s(self) -> float:
        """The period of the blocks, s. :meth:`poll` touches only this writer and its port
        (never waiting for a reader), so the daemon may poll it from a thread of its own
        (gyroservice/daemon/line_sender.py)."""
        return self._period.period_s

    def poll(self, now_s: float) -> int:
        """Write the sentences when due; returns bytes written (0 if not due / failed)."""
        self._gate.tick(now_s)
        if not self._period.due(now_s):
            return 0
        if self._port is None:
            self.write_errors.fail("port not open")
            return 0
        payload = self.payload(now_s)
        try:
            written = self._port.write(payload)
        except (serial.SerialException, OSError) as exc:
            self.write_errors.fail(exc)
            return 0
        self.write_errors.ok()
        written = len(payload) if written is None else written
        self.bytes_written += written
        return written
