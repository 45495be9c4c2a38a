"""The engine's processing chain, synchronous and driven by data: driver ->
motion classifier (the stationarity monitor) -> aligner -> state machine (-> navigator,
:mod:`gyroservice.engine.navigation`) -> the :class:`~gyroservice.snapshot.Snapshot`
the outputs, the status and the recorder read.

The state machine knows no method: it decides from the aligner's declaration
(``needs``, a :class:`~gyroservice.aligners.base.Window`) and the classifier's verdict
on each window (:class:`~gyroservice.state.BaseMotion`).

Every duration is counted in samples at ``rate_hz``, never on the wall clock, so the
same :class:`Pipeline` runs the live daemon (:mod:`gyroservice.daemon.service`) and
``replay`` (:mod:`gyroservice.daemon.commands`). States and their transitions are
described in :mod:`gyroservice.daemon.service` and docs/guide/daemon.md; every re-alignment and
refinement decision in :mod:`gyroservice.engine.realignment`. No asyncio, no I/O of its
own, no outputs.
"""

from __future__ import annotations

import logging
import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from typing import Any

import numpy as np

from ..aiding.records import AidingRecord
from ..aligners.base import Solution, WindowContext, make_aligner, solved_at_latest_sample
from ..earth import Site
from ..errors import AlignmentError
from ..faults import BiasStepDetector
from ..samples import ImuBlock
from ..snapshot import Snapshot
from ..state import BaseMotion, DaemonState
from ..stationarity import MotionEvent, StationarityMonitor, swaying_refusal
from .follow import AttitudeFollower, angles
from .heave import HeaveFilter, MotionBlock
from .hot_start import START_RESTORED, START_UNDER_WAY, HotStart, HotStartVerdict, SavedSolution, StartInfo
from .mounting import Mounting
from .navigation import UNDER_WAY_MPS, NavigationMode, NavigationOptions
from .options import EngineOptions
from .realignment import REFINE_HOLD_S, Realignment, RealignMode
from .speed_correction import UNDER_WAY_NO_SPEED, SpeedAiding, corrected_solution
from .under_way import UnderWayStart, first_window_s

log = logging.getLogger("gyroservice.daemon")

# short names of the states (re-exported by service)
WAITING = DaemonState.WAITING_STATIONARY
ALIGNING = DaemonState.ALIGNING
ALIGNED = DaemonState.ALIGNED
MOTION = DaemonState.MOTION
FAULT = DaemonState.FAULT
RESTORED = DaemonState.RESTORED

REFINE_EVERY_S = 10.0  # recompute the published solution this often (data time) once aligned


class Pipeline:
    """Driver -> stationarity -> aligner -> state, for one input stream. Synchronous.
    ``options``: :class:`~gyroservice.engine.options.EngineOptions` (``from_config``);
    ``driver``: the input's driver (:mod:`gyroservice.drivers`, made by the daemon or
    ``replay``) for :meth:`feed_bytes` / :meth:`feed_can`; None: blocks come through
    :meth:`process` only. ``on_state(state, reason)`` on every change of state."""

    def __init__(
        self,
        options: EngineOptions,
        *,
        driver: Any = None,
        on_state: Callable[[DaemonState, str], None] | None = None,
    ) -> None:
        o = self.options = options
        self.rate_hz = float(o.rate_hz)
        self.profile: Any = o.profile  # a SensorProfile (or None)
        self.site: Site = o.site
        self.driver: Any = driver
        self.monitor = StationarityMonitor(
            self.rate_hz, self.profile, o.max_rate_dps, o.max_vibration_mg, o.window_s, **o.classifier_options
        )
        self.aligner = make_aligner(o.method, self.site, self.profile, o.aligner_options)
        self.needs = self.aligner.needs
        self.aligner.bind(
            WindowContext(self.rate_hz, o.window_s, o.duration_s, o.max_rate_dps, o.max_vibration_mg)
        )
        duration_s = max(o.duration_s, self.needs.min_duration_s)
        self.needed_samples = max(1, int(round(duration_s * self.rate_hz)))
        self._configured_samples = self.needed_samples  # needed_samples is shorter while aligning under way
        self._short_window = False
        self.refine_samples = max(1, int(round(REFINE_EVERY_S * self.rate_hz)))
        # every re-alignment / refinement decision: mode, periodic clock, counters
        self.realign = Realignment(
            int(round(o.realign_interval_s * self.rate_hz)) if o.realign_interval_s else None,
            self.refine_samples,
        )
        self._on_state = on_state
        self.state = WAITING
        self.state_reason = "waiting for data"
        self.solution: Solution | None = (
            None  # last Solution (kept through MOTION for status; never published then)
        )
        self._fix = Snapshot()  # the published angles and sigma (state, rate ... filled by ``snapshot``)
        self._rate_rad_s: float | None = None  # the published rate of turn (rad/s, the heading's rate)
        self.samples_in = 0
        self.replayed_aiding: Any = None  # a replay's aiding log and its counters, set by the replay
        self.aligned_samples = 0  # stationary samples in the current alignment
        self._since_solve = 0
        self._realigning = False
        self.motion_events = 0
        self.last_motion_reason: str | None = None
        self.alignment_errors = 0
        self.alignments = 0
        self.last_t_s: float | None = None
        self._C_nb: np.ndarray | None = None
        # samples not yet judged by the monitor: at most one window + one block
        self._pending: list[ImuBlock] = []
        self._pending_n = 0
        self._w_ie_n = [float(v) for v in self.site.earth_rate_ned_rad_s]  # Earth rate in NED, rad/s
        # the IMU's mounting on the vessel: every snapshot handed out is the vessel's
        # (gyroservice.engine.mounting); inside, the engine works in the IMU's axes
        self.mounting: Mounting = o.mounting
        self._C_vb: list[list[float]] | None = (
            self.mounting.C_bv.T.tolist() if self.mounting.configured else None
        )
        self._w_nv_v_rad_s: list[float] | None = None  # the vessel's last mean rate relative to NED
        # heave, surge and sway at the reference point (gyroservice.engine.heave): the motion
        # of every sample of the last block, while there is an attitude to turn it with
        self.heave: HeaveFilter | None = (
            None if o.heave is None else HeaveFilter(self.rate_hz, o.heave, self.mounting, self.site)
        )
        self._motion_block: MotionBlock | None = None
        self._motion_first = 0  # the block's sample the motion block starts at
        # process_stepped: (samples_in at which it holds, Snapshot) after every judged window
        self._timeline: list[tuple[int, Snapshot]] | None = None
        self.aid_received: dict[str, int] = {}  # aiding records per source (see aid)
        # the last accepted aiding record's data time and the filter's used / rejected per
        # source, of the navigators no longer running (see last_aid_t_s, aid_counts)
        self._aid_accepted_t_s: float | None = None
        self._aid_done: dict[str, dict[str, int]] = {}
        # an aligner whose solution is the attitude at its latest sample: the published
        # attitude follows the gyro between solves (gyroservice.engine.follow); made at the first
        # such solve (the declaration is read at every solve: a delegating aligner may change it)
        self._follower = None
        self._anchors: list[tuple[int, np.ndarray | None]] = []  # solves in this block: (count, C_nb or None)
        self._follow_evals: list[int] = []  # process_stepped: counts to carry the attitude to
        self._followed: dict[
            int, tuple[float, float, float, np.ndarray]
        ] = {}  # count -> (roll, pitch, yaw, C_nb)
        # navigation mode (gyroservice.engine.navigation): a navigator from the first
        # solution on; its attitude anchors the follower after every window
        self._navigation_on = bool(o.navigation)
        self.nav: NavigationMode | None = None
        self.nav_options = NavigationOptions(
            o.nav_filter,
            o.degraded_sigma_deg,
            o.aiding_expected,
            o.lost_after_s,
            self.site,
            self.profile,
            self.rate_hz,
            self.monitor.window_n,
        )
        self.bias_steps = BiasStepDetector(self.rate_hz, self.profile)  # sensor faults (gyroservice.faults)
        # how this run started and the hot start's check (gyroservice.engine.hot_start)
        self.start_info = StartInfo()
        self.hot_start: HotStart | None = None
        self._make_hot: Callable[[float], HotStart] | None = None
        # the aiding's speed, for the speed correction of a gyrocompass solution found under
        # way (gyroservice.engine.speed_correction); the sigmas are the navigation filter's
        nf = o.nav_filter
        self.speed_aiding = SpeedAiding(
            self.site.latitude_rad,
            self.site.height_m,
            stw_sigma_mps=nf.stw_sigma_mps,
            current_sigma_mps=nf.current_sigma_mps,
            sog_sigma_mps=nf.sog_sigma_mps,
            cog_sigma_rad=math.radians(nf.cog_sigma_deg),
        )
        self.speed_corrections = 0  # solutions corrected for the speed (first, refinements)
        self._no_speed_logged = False  # UNDER_WAY_NO_SPEED in the journal once per passage
        # the start under way (engine.under_way): with navigation and aiding, before any heading
        f = o.nav_filter
        self.under_way: UnderWayStart | None = (
            UnderWayStart(
                self.rate_hz,
                self.site,
                self.profile,
                sog_sigma_mps=f.sog_sigma_mps,
                cog_sigma_deg=f.cog_sigma_deg,
                stw_sigma_mps=f.stw_sigma_mps,
            )
            if self._navigation_on and o.aiding_expected
            else None
        )
        if self._navigation_on and self._follower is None:
            self._follower = AttitudeFollower(self.site.earth_rate_ned_rad_s, self.rate_hz)

    # ---------------------------------------------------------------- input
    def feed_bytes(self, data: bytes) -> int:
        """Bytes of a stream input through the driver into :meth:`process`; the samples taken."""
        return self.process(self._driver().feed(data))

    def feed_can(self, messages: list[Any]) -> int:
        """CAN messages of a CAN input through the driver into :meth:`process`; the samples taken."""
        return self.process(self._driver().feed_can(messages))

    def _driver(self) -> Any:
        if self.driver is None:
            raise RuntimeError("this pipeline was made without a driver: hand it ImuBlocks through process()")
        return self.driver

    @property
    def last_aid_t_s(self) -> float | None:
        """Data time of the last accepted aiding record (None: none yet): used by the
        navigator's filter, or, while there is no navigator (before the alignment, or
        navigation off), decoded and in range. A record the filter rejected (gate, stale,
        the queue full) is not accepted: "aiding lost" (:class:`~gyroservice.aiding.clock.AidingClock`)
        counts from this."""
        a = self._aid_accepted_t_s
        b = self.nav.last_aid_t_s if self.nav is not None else None
        return b if a is None else a if b is None else max(a, b)

    def aid_counts(self) -> dict[str, dict[str, int]]:
        """Aiding records per record source (``"n2k:129026"``, ...): ``received`` (handed to
        the pipeline), ``used`` and ``rejected`` by the navigator's filter, since the start
        (over navigator restarts)."""
        out = {src: {"received": n, "used": 0, "rejected": 0} for src, n in self.aid_received.items()}
        done = self._aid_done
        live = self.nav.source_counters() if self.nav is not None else {}
        for counts in (done, live):
            for src, c in counts.items():
                o = out.setdefault(src, {"received": 0, "used": 0, "rejected": 0})
                o["used"] += c["used"]
                o["rejected"] += c["rejected"]
        return dict(sorted(out.items()))

    def aid(self, record: AidingRecord) -> None:
        """An aiding record (:mod:`gyroservice.aiding.records`, ``t_s`` on this data
        clock): counted per source, and handed to the navigator while navigating (its
        counters received / used / rejected per kind are in :meth:`navigation_status`, per
        source in :meth:`aid_counts`); before the first alignment there is nothing to aid,
        and a record decoded and in range is accepted as it is."""
        self.aid_received[record.source] = self.aid_received.get(record.source, 0) + 1
        self.speed_aiding.take(record)
        if self.nav is None:
            last = self._aid_accepted_t_s
            self._aid_accepted_t_s = record.t_s if last is None or record.t_s > last else last
            if self.under_way is not None:
                self.under_way.aid(record)
        else:
            self.nav.aid(record)
            if self.under_way is not None and self.under_way.following:
                self.under_way.aid(record)
            if self.state == DaemonState.DEGRADED:  # aiding back: not degraded any more, at once
                self._set_state(
                    *self.nav.state_for(
                        self.nav.nav.motion or BaseMotion.STILL,
                        self.last_t_s if self.last_t_s is not None else record.t_s,
                    )
                )

    def samples_to_window(self) -> int:
        """Samples still missing before the stationarity monitor completes its next window
        (state changes - ALIGNING, ALIGNED, MOTION, refinements - only happen there)."""
        return self.monitor.window_n - self._pending_n

    def bytes_wanted(self) -> int | None:
        """Bytes that complete the next window, for fixed-length framed drivers (None
        otherwise). The serial reader asks for exactly that many (bounded by its
        timeout), so the read that carries a window-completing frame returns at once
        while the reads in between are large."""
        d = self.driver
        return d.bytes_wanted(self.samples_to_window()) if d is not None and d.kind == "stream" else None

    def restart(self, reason: str) -> None:
        """Input lost / reconnected / silent: forget everything but the counters."""
        self.restarts = getattr(self, "restarts", 0) + 1
        self.last_restart_reason = reason
        if hasattr(self.driver, "reset"):
            try:
                self.driver.reset()
            except Exception:  # pragma: no cover - drivers never raise by contract
                log.exception("driver reset failed")
        self.monitor.reset()
        self.aligner.reset()
        self.bias_steps.reset()
        self._pending, self._pending_n = [], 0
        self.aligned_samples = 0
        self.solution = None
        self._C_nb = None
        self._fix, self._rate_rad_s = Snapshot(), None
        if self.heave is not None:
            self.heave.reset()
            self._motion_block = None
        if self.nav is not None:  # its counts and its last accepted record outlive it
            self._aid_accepted_t_s = self.last_aid_t_s
            for src, c in self.nav.source_counters().items():
                o = self._aid_done.setdefault(src, {"used": 0, "rejected": 0})
                o["used"] += c["used"]
                o["rejected"] += c["rejected"]
        self.nav = None
        if self.under_way is not None:
            self.under_way.stop(reason)
        self.realign.stopped()
        if self._follower is not None:
            self._anchors.append((self.samples_in, None))
        self._set_state(WAITING, reason)

    # ---------------------------------------------------------------- core
    def process(self, block: ImuBlock) -> int:
        n = len(block)
        if n == 0:
            return 0
        self.samples_in += n
        self.last_t_s = float(block.t_s[-1])
        if self.start_info.first_sample_t_s is None:
            self.start_info.first_sample_t_s = float(block.t_s[0])
            if self._make_hot is not None:
                make, self._make_hot = self._make_hot, None
                self.arm_hot_start(make)
        # the rate of turn is the heading's rate from the gyro's mean over the block, with the
        # attitude at its start (or, for the block that gave the first heading, the one just
        # found): never a difference of headings, so no restart of the navigator or the
        # follower (a refinement, a re-alignment) shows in it
        C_start = self._C_nb if self.state.publishes_heading else None
        if self.heave is not None and C_start is not None:
            self._heave_block(block, C_start)
        self._ingest(block)
        if self.heave is not None and C_start is None:
            self._heave_from_anchor(block)
        if self._follower is not None:
            self._follow(block)
        if C_start is None and self.state.publishes_heading:
            C_start = self._C_nb
        self._rate_rad_s = None if C_start is None else self._block_rate(block, C_start)
        return n

    def _heave_block(self, block: ImuBlock, C_start: np.ndarray, first: int = 0) -> None:
        """The heave filter over ``block`` from its sample ``first`` on, with the attitude
        before that sample; over a flagged sample it starts again (from the next block)."""
        assert self.heave is not None
        piece = block if first == 0 else block.select(slice(first, None))
        self._motion_first = first
        if not piece.valid.all():
            self.heave.reset()
            self._motion_block = None
            return
        # the navigator's velocity (aided under way) for the Coriolis term; at rest without one
        nav_state = None if self.nav is None else getattr(self.nav, "snapshot", None)
        v = None if nav_state is None else nav_state.velocity_ned_mps
        self._motion_block = self.heave.process(piece.accel_mps2, piece.gyro_rad_s, C_start, v)

    def _heave_from_anchor(self, block: ImuBlock) -> None:
        """No attitude before ``block``: the heave filter starts at the first solve in it
        that the block ends with a published heading on (its anchor: the sample count and
        the attitude there), so that it starts at the same sample however the samples are
        split into blocks (a replay's large ones, the daemon's small reads); otherwise it
        waits (reset)."""
        assert self.heave is not None
        self.heave.reset()
        self._motion_block = None
        if not self.state.publishes_heading:
            return
        start = self.samples_in - len(block)
        found = None
        for count, C_nb in self._anchors:
            if C_nb is None:
                found = None
            elif found is None:
                found = (count, C_nb)
        if found is not None and found[0] - start < len(block):
            self._heave_block(block, found[1], max(0, found[0] - start))

    def _follow(self, block: ImuBlock) -> None:
        """Carry the attitude of the solves (anchors) in ``block`` and before it to the
        block's last sample (and to the counts ``process_stepped`` asks for); publish it
        when ALIGNED on a solution that has an anchor."""
        f = self._follower
        assert f is not None
        start = self.samples_in - len(block)  # count before the block's first sample
        anchors, self._anchors = self._anchors, []
        if not f.anchored and not anchors:
            return
        g = block.gyro_rad_s
        if not block.valid.all():  # hold the last valid rate over a flagged sample (0 before any)
            idx = np.where(block.valid, np.arange(len(g)), -1)
            np.maximum.accumulate(idx, out=idx)
            g = np.where((idx >= 0)[:, None], g[np.maximum(idx, 0)], 0.0)
        dth = g * (1.0 / self.rate_hz)
        evals = self._follow_evals
        pos = 0
        out: dict[int, np.ndarray] = {}
        for count, C_nb in anchors:
            k = count - start
            if f.anchored and k > pos:
                out.update(
                    f.advance(dth[pos:k], evals[bisect_right(evals, f.count) : bisect_left(evals, count)])
                )
            if C_nb is None:
                f.drop()
                out.pop(count, None)
            else:
                f.anchor(C_nb, count)
                out.update(f.advance(dth[k:k]))  # the attitude at the anchor itself
            pos = k
        if f.anchored:
            out.update(f.advance(dth[pos:], evals[bisect_right(evals, f.count) :]))
        if self._timeline is not None:
            self._followed = dict(zip(out, angles(np.array(list(out.values())).reshape(-1, 4)), strict=True))
        if f.anchored and self.state.publishes_heading and self._fix.heading_rad is not None:
            roll, pitch, yaw, C_nb = angles(out[self.samples_in][None])[0]
            self._fix = Snapshot(
                heading_rad=yaw, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw, sigma_rad=self._fix.sigma_rad
            )
            self._C_nb = C_nb

    def _block_rate(self, block: ImuBlock, C_nb: np.ndarray) -> float | None:
        """Rate of turn over ``block``: down component of its mean rate in NED."""
        valid = block.valid
        g = block.gyro_rad_s
        m = len(block) if valid.all() else int(np.count_nonzero(valid))
        s = np.add.reduce(g if m == len(block) else g[valid], axis=0)
        return self._rate_of_turn(C_nb, s.tolist(), m)

    def process_stepped(
        self,
        block: ImuBlock,
        step: int,
        on_step: Callable[[float, Snapshot], None],
        wanted: Callable[[float], bool] | None = None,
    ) -> int:
        """``process(block)`` in one go, then ``on_step(t_s, snapshot)`` for every piece of
        ``step`` samples (pieces counted from the first sample of the stream, the last one
        cut at the block's end), with what ``process`` and ``snapshot`` would have given had
        the pieces come one at a time: ``t_s`` the time of the piece's last sample,
        ``snapshot`` the state after it, its ``rate_rad_s`` the piece's mean rate of turn
        (the heading's rate from the gyro, with the attitude known at its start, or just found in it). For
        ``replay``: the publisher runs on the data clock without per-step
        pipeline work (tests/test_replay_stepping.py checks the output byte for byte).
        ``wanted(t_s)``: whether ``on_step`` wants the piece ending at ``t_s`` (replay's
        publisher has nothing due for half of them); the others are neither built nor
        handed over."""
        n = len(block)
        if n == 0:
            return 0
        step = max(1, int(step))
        a0 = self.samples_in
        timeline = [(a0, self._imu_snapshot())]
        self._timeline = timeline
        ends = list(range(step - a0 % step, n, step)) + [n]
        self._followed = {}
        self._follow_evals = [a0 + e for e in ends]
        try:
            self.process(block)
        finally:
            self._timeline = None
            self._follow_evals = []
        followed, self._followed = self._followed, {}
        motion, first = self._motion_block, self._motion_first

        starts = [0] + ends[:-1]
        v = block.valid
        if v.all():
            sums = np.add.reduceat(block.gyro_rad_s, starts, axis=0)
            counts = np.diff([0] + ends)
        else:
            sums = np.add.reduceat(np.where(v[:, None], block.gyro_rad_s, 0.0), starts, axis=0)
            counts = np.add.reduceat(v.astype(np.int64), starts)
        t_end = block.t_s[np.asarray(ends) - 1].tolist()
        count_list, sum_list = counts.tolist(), sums.tolist()
        j, rate = 0, None
        before_C, before_publishes = timeline[0][1].C_nb, timeline[0][1].publishes_heading
        last = len(ends) - 1
        for p, e in enumerate(ends):
            while j + 1 < len(timeline) and timeline[j + 1][0] <= a0 + e:
                j += 1
            at = timeline[j][1]
            publishes = at.publishes_heading
            fol = followed.get(a0 + e)
            roll: float | None
            pitch: float | None
            heading: float | None
            yaw: float | None
            C_after: np.ndarray | None
            if fol is not None and publishes and at.heading_rad is not None:  # the attitude followed to here
                roll, pitch, heading, yaw, C_after = fol[0], fol[1], fol[2], fol[2], fol[3]
            else:
                roll, pitch, heading, yaw, C_after = (
                    at.roll_rad,
                    at.pitch_rad,
                    at.heading_rad,
                    at.yaw_rad,
                    at.C_nb,
                )
            # the attitude known at the piece's start; for the piece that gave the first
            # heading, the one just found (as process does)
            C = before_C if before_publishes else C_after if publishes else None
            before_C, before_publishes = C_after, publishes
            handed = wanted is None or wanted(t_end[p])
            if not handed and p != last:  # the last piece's rate is the pipeline's from here on
                continue
            rate = None if C is None else self._rate_of_turn(C, sum_list[p], count_list[p])
            if handed:
                after = Snapshot(
                    at.state,
                    heading,
                    rate,
                    roll,
                    pitch,
                    yaw,
                    at.progress_pct,
                    at.sigma_rad,
                    C_after,
                    at.navigating,
                    at.method_used,
                    None if motion is None or e - 1 < first else motion.at(e - 1 - first),
                )
                on_step(t_end[p], after if self._C_vb is None else self.mounting.vessel_snapshot(after))
        self._rate_rad_s = rate
        return n

    def _rate_of_turn(self, C_nb: np.ndarray, gyro_sum_rad_s: list[float], count: int) -> float | None:
        """Rate of turn, rad/s (+ = starboard): the rate of change of the heading, as NMEA 2000
        127251 defines it, from the mean of ``count`` body rates (their sum given) with the
        attitude ``C_nb`` (body FRD to NED) known at their start; Earth rate removed.

        With (p, q, r) the body rate relative to NED, the ZYX Euler kinematics give
        psi_dot = (q sin(roll) + r cos(roll)) / cos(pitch); with the last row of C_nb,
        (-sin(pitch), cos(pitch) sin(roll), cos(pitch) cos(roll)), that is
        (q c21 + r c22) / (c21^2 + c22^2). It differs from the body rate about NED down by
        roll_dot sin(pitch): small, but on a rolling, pitched hull the heading's rate is what
        an autopilot or a rate-of-turn indicator reads. Within 0.1 deg of +-90 deg pitch
        (heading undefined) the rate about NED down stands in. Plain floats, the same for
        ``process`` and ``process_stepped``. With a mounting that rotates, the vessel's
        rate of turn: the body rate in vessel axes, C_v^n for C_b^n."""
        if not count:
            return None
        if self._C_vb is not None:
            return self._vessel_rate_of_turn(C_nb, gyro_sum_rad_s, count)
        (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = C_nb.tolist()
        wn, we, wd = self._w_ie_n
        s0, s1, s2 = gyro_sum_rad_s
        # body rate relative to NED: mean gyro minus Earth rate in body (C_nb^T w_ie^n)
        q = s1 / count - (c01 * wn + c11 * we + c21 * wd)
        r = s2 / count - (c02 * wn + c12 * we + c22 * wd)
        level = c21 * c21 + c22 * c22  # cos(pitch)^2
        if level < 3e-6:  # |pitch| within 0.1 deg of 90 deg
            p = s0 / count - (c00 * wn + c10 * we + c20 * wd)
            return c20 * p + c21 * q + c22 * r
        return (q * c21 + r * c22) / level

    def _vessel_rate_of_turn(self, C_nb: np.ndarray, gyro_sum_rad_s: list[float], count: int) -> float | None:
        """``_rate_of_turn`` of the vessel: the IMU's mean rate relative to NED (Earth rate
        removed in IMU axes) turned into vessel axes, with C_v^n = C_b^n C_v^b; the vessel's
        rate is kept for the reference point's velocity."""
        (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = C_nb.tolist()
        wn, we, wd = self._w_ie_n
        s0, s1, s2 = gyro_sum_rad_s
        # the IMU's mean rate relative to NED (gyro minus C_nb^T w_ie^n), then w_v = C_b^v w_b
        wx = s0 / count - (c00 * wn + c10 * we + c20 * wd)
        wy = s1 / count - (c01 * wn + c11 * we + c21 * wd)
        wz = s2 / count - (c02 * wn + c12 * we + c22 * wd)
        assert self._C_vb is not None
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = self._C_vb  # C_v^b
        p = a00 * wx + a10 * wy + a20 * wz
        q = a01 * wx + a11 * wy + a21 * wz
        r = a02 * wx + a12 * wy + a22 * wz
        self._w_nv_v_rad_s = [p, q, r]
        # the last row of C_v^n = C_b^n C_v^b
        v20 = c20 * a00 + c21 * a10 + c22 * a20
        v21 = c20 * a01 + c21 * a11 + c22 * a21
        v22 = c20 * a02 + c21 * a12 + c22 * a22
        level = v21 * v21 + v22 * v22
        if level < 3e-6:
            return v20 * p + v21 * q + v22 * r
        return (q * v21 + r * v22) / level

    @property
    def snapshot(self) -> Snapshot:
        """The one view of the solution as of the last sample read (state, progress, the
        published angles, sigma and rate of turn, ``C_nb``, the method): what the outputs,
        the status and the recorder read (``.published()`` for what may go out). The
        vessel's (``[mounting]``: gyroservice.engine.mounting), at its reference point."""
        snap = self._imu_snapshot()
        return snap if self._C_vb is None else self.mounting.vessel_snapshot(snap)

    def _imu_snapshot(self) -> Snapshot:
        """``snapshot`` in the IMU's axes (the rate of turn the vessel's): what the engine
        carries inside (process_stepped's timeline)."""
        f = self._fix
        return Snapshot(
            self.state,
            f.heading_rad,
            self._rate_rad_s,
            f.roll_rad,
            f.pitch_rad,
            f.yaw_rad,
            self.progress,
            f.sigma_rad,
            self._C_nb,
            self.nav is not None,
            self.method_used,
            None if self._motion_block is None else self._motion_block.at(-1),
        )

    def _ingest(self, block: ImuBlock) -> None:
        """Hand samples to the stationarity monitor; judged windows go on to the aligner."""
        self._pending.append(block)
        self._pending_n += len(block)
        w0 = self.monitor.windows
        events = self.monitor.update(block)
        done = self.monitor.windows - w0
        if done:
            self._judge(done, events)

    def _judge(self, done: int, events: list[MotionEvent]) -> None:
        wn = self.monitor.window_n
        allb = ImuBlock.concat(self._pending)
        reasons = {ev.t_s: ev for ev in events}
        starts = allb.t_s[0 : done * wn : wn].tolist()
        base = self.samples_in - len(allb)  # samples_in at the first sample of allb
        needs = self.needs
        self._watch_bias(allb, done, wn, reasons, starts)
        k = 0
        while k < done:
            t0 = starts[k]
            if self.hot_start is not None and not self.hot_start.done:
                self._hot_window(
                    allb.select(slice(k * wn, (k + 1) * wn)), reasons.get(t0), base + (k + 1) * wn
                )
            if self._under_way_window(allb, k, wn, base, reasons.get(t0)):
                k += 1
                self._mark(base + k * wn)
            elif self.nav is not None:  # navigating: every window to the navigator (and a re-alignment)
                self._navigate_window(
                    allb.select(slice(k * wn, (k + 1) * wn)),
                    reasons.get(t0),
                    base + (k + 1) * wn,
                    float(allb.t_s[(k + 1) * wn - 1]),
                )
                self._under_way_follow(allb, k, wn, base, reasons.get(t0))
                k += 1
                self._mark(base + k * wn)
            elif needs.through_motion:  # every window to the aligner, with its verdict
                j = self._quiet(reasons, starts, k, done)
                if j > k:  # nothing to decide in them: in one call
                    k = self._quiet_run(allb, k, j)
                    continue
                self._window_through(
                    allb.select(slice(k * wn, (k + 1) * wn)), reasons.get(t0), t0, base + (k + 1) * wn
                )
                k += 1
                self._mark(base + k * wn)
                self._start_navigation(base + k * wn, float(allb.t_s[k * wn - 1]))
            elif not self._takes(reasons, t0):
                self._motion(reasons[t0])
                k += 1
                self._mark(base + k * wn)
            else:  # a run of accepted windows
                j = k + 1
                hot = (
                    self.hot_start is not None and not self.hot_start.done
                )  # its check goes window by window
                while j < done and not hot and self._takes(reasons, starts[j]):
                    j += 1
                k += self._stationary(allb.select(slice(k * wn, j * wn)), j - k, base + k * wn)
                self._start_navigation(base + k * wn, float(allb.t_s[k * wn - 1]))
        rest = allb.select(slice(done * wn, None))
        self._pending = [rest] if len(rest) else []
        self._pending_n = len(rest)

    def _watch_bias(
        self, allb: ImuBlock, done: int, wn: int, reasons: dict[float, MotionEvent], starts: list[float]
    ) -> None:
        """The bias-step detector (gyroservice.faults) on the windows of a still base (reset by
        any other verdict: on a swaying base the 1-16 s means carry the sway's tilt and
        acceleration, which a moored hull's 10-25 s periods do not average out, and read as
        steps of mg: a false alarm would restart the alignment). A step restarts the alignment window from
        now (the data
        before it has the old bias, and a window across it would be biased by the step
        times the part after it); once aligned the published heading is kept meanwhile (it
        was found before the step: the unit did not turn). Navigating, it is flagged only."""
        det = self.bias_steps
        if self.nav is not None and self.nav.nav.motion is BaseMotion.MOVING:
            det.reset()
            return
        steps, k0 = [], 0  # runs of windows not moving, each in one call
        for k in range(done + 1):
            if k < done and self._verdict(reasons, starts[k]) is BaseMotion.STILL:
                continue
            if k > k0:
                steps += det.update(allb.select(slice(k0 * wn, k * wn)))
            if k < done:
                det.reset()
            k0 = k + 1
        for step in steps:
            if self.nav is not None:
                continue
            log.warning(
                "bias step: the alignment window restarts (%s)",
                step.describe(),
                extra={"event": "bias_step_restart", **step.as_dict()},
            )
            self.aligner.reset()
            self.aligned_samples = 0
            self._since_solve = 0
            if self.state == ALIGNED:
                self._realigning = True
            elif self.state == ALIGNING:
                self._set_state(ALIGNING, f"{step.describe()}: the alignment window restarts")

    def _takes(self, events: dict[float, MotionEvent], t0_s: float) -> bool:
        """Whether the aligner takes the window starting at ``t0_s``. A provisional MOVING
        window (the classifier's horizon cannot yet tell swaying from moving) goes to an
        aligner that works on a swaying base, as ``auto`` keeps it in sway's window: else
        method ``sway`` would restart on every window of its first horizon and only begin
        once the classifier says SWAYING. A definite MOVING verdict restarts it."""
        ev = events.get(t0_s)
        if ev is not None and ev.provisional and self.needs.takes(BaseMotion.SWAYING):
            return True
        return self.needs.takes(self._verdict(events, t0_s))

    @staticmethod
    def _verdict(events: dict[float, MotionEvent], t0_s: float) -> BaseMotion:
        """The classifier's verdict on the window starting at ``t0_s`` (its events carry
        the verdict and reason of every window that is not still)."""
        ev = events.get(t0_s)
        return BaseMotion.STILL if ev is None else ev.verdict

    def _motion_reason(self, event: MotionEvent) -> str:
        """Why a window the aligner does not take shows MOTION: on a swaying base, that the
        method needs a still one; else the classifier's reason."""
        return swaying_refusal(self.aligner.name) if event.verdict is BaseMotion.SWAYING else event.reason

    @property
    def base_motion(self) -> BaseMotion | None:
        """The classifier's verdict on the last window (None before the first)."""
        return self.monitor.last_verdict if self.monitor.windows else None

    @property
    def method_used(self) -> str | None:
        """The method of the last solution (a composed method's part: ``auto`` -> sway ...)."""
        sol = self.solution
        return None if sol is None else (sol.method_used or sol.method)

    @property
    def data_used(self) -> dict[str, Any] | None:
        """Which data the last solution used: its seconds, the window's (auto: the data since
        the alignment (re)started; other methods: the same) and, for auto, why that part."""
        sol = self.solution
        if sol is None:
            return None
        auto = sol.details.get("auto") if isinstance(sol.details, dict) else None
        window_s = float(auto.get("window_s", sol.duration_s)) if auto else float(sol.duration_s)
        out = {
            "data_used_s": float(sol.duration_s),
            "window_s": window_s,
            "text": f"{sol.duration_s:.0f} of {window_s:.0f} s",
        }
        if auto:
            out["because"] = auto.get("because")
        return out

    def _motion(self, event: MotionEvent) -> None:
        reason, t_s = self._motion_reason(event), event.t_s
        self.motion_events += 1
        self.last_motion_reason = reason
        self.aligner.reset()
        self.aligned_samples = 0
        self._since_solve = 0
        self._C_nb = None
        self._fix, self._rate_rad_s = Snapshot(), None
        log.warning("motion detected: %s", reason, extra={"event": "motion", "reason": reason, "t_s": t_s})
        self._set_state(MOTION, reason)

    def _mark(self, samples_in: int) -> None:
        """process_stepped: the state from sample count ``samples_in`` on is the current one
        (and the first heading's data time, once one is published)."""
        if self.start_info.first_heading_t_s is None and self.state.publishes_heading:
            self.start_info.heading_at(self._t_at(samples_in))
        if self._timeline is not None:
            self._timeline.append((samples_in, self._imu_snapshot()))

    def _stationary(self, run: ImuBlock, windows: int, base: int) -> int:
        """``windows`` consecutive stationary windows (``run``, ``window_n`` samples each;
        its first sample at sample count ``base``). The decisions (first alignment,
        refinement, periodic realignment) are taken at window ends exactly as if the
        windows came one by one; the aligner gets the samples between two decisions in
        one call. Returns the windows taken: all, or (navigation on) up to the first
        solution, after which the navigator takes the windows."""
        if self.state in (WAITING, MOTION):
            self._set_state(ALIGNING, "stationary")
        wn = len(run) // windows
        fed = 0  # windows of ``run`` already in the aligner

        def feed(upto: int) -> None:
            nonlocal fed
            if upto > fed:
                self.aligner.update(run.select(slice(fed * wn, upto * wn)))
                fed = upto

        for i in range(windows):
            if self.state == ALIGNED and self.realign.interval_due(self.aligned_samples):
                feed(i)
                log.info("periodic realignment: restarting the aligner (previous heading kept)")
                self.aligner.reset()
                self.aligned_samples = 0
                self._since_solve = 0
                self._realigning = True
            self.aligned_samples += wn
            self._since_solve += wn
            if self.aligned_samples >= self.needed_samples and (
                self.state in (ALIGNING, RESTORED)
                or self._since_solve >= self.refine_samples
                or self._realigning
            ):
                feed(i + 1)
                self._realigning = False
                self._solve(base + (i + 1) * wn)
            self._mark(base + (i + 1) * wn)
            if self._navigation_on and self.state == ALIGNED:
                return i + 1
        feed(windows)
        return windows

    def _solve(self, anchor: int | None = None) -> None:
        """Solve; ``anchor``: the sample count the solution holds at (the last sample the
        aligner has), for an aligner whose attitude is followed between solves (None:
        unknown, the attitude is then published as solved, not followed)."""
        self._since_solve = 0
        try:
            sol = self.aligner.solution()
        except AlignmentError as exc:
            self.alignment_errors += 1
            log.warning("alignment failed: %s; restarting", exc)
            self.aligner.reset()
            self.aligned_samples = 0
            self._set_state(ALIGNING, f"alignment failed: {exc}")
            return
        sol = self._speed_corrected(sol)
        uw = self.under_way
        if uw is not None and not uw.takes_first_answer(
            sol, self.aligned_samples >= self._configured_samples
        ):
            return  # aligning under way: a first window's answer too uncertain, its full window
        first = self.state != ALIGNED
        if self.state is RESTORED:
            self._confirm_restored(sol)
        self.solution = sol
        self.alignments += first
        roll, pitch, yaw = sol.euler_rad
        self._C_nb = np.asarray(sol.C_bn).T
        follows = anchor is not None and solved_at_latest_sample(self.aligner, sol)
        if follows and self._follower is None:
            self._follower = AttitudeFollower(self.site.earth_rate_ned_rad_s, self.rate_hz)
        if self._follower is not None:
            # not followed: published as solved from the solve on (at the block's end if its
            # sample is unknown: the through-motion path, where no aligner follows today)
            if follows and anchor is not None:
                self._anchors.append((anchor, self._C_nb))
            else:
                self._anchors.append((anchor if anchor is not None else self.samples_in, None))
        self._fix = Snapshot(
            heading_rad=float(yaw) % (2 * math.pi),
            roll_rad=float(roll),
            pitch_rad=float(pitch),
            yaw_rad=float(yaw) % (2 * math.pi),
            sigma_rad=math.radians(sol.heading_sigma_deg) if math.isfinite(sol.heading_sigma_deg) else None,
        )
        if first:
            log.info(
                "aligned: heading %.3f deg (sigma %.3f deg) after %.1f s of stationary data, method %s",
                sol.heading_deg,
                sol.heading_sigma_deg,
                self.aligned_samples / self.rate_hz,
                self.method_used,
                extra={
                    "event": "aligned",
                    "heading_deg": sol.heading_deg,
                    "method_used": self.method_used,
                    "heading_sigma_deg": sol.heading_sigma_deg,
                    "roll_deg": sol.roll_deg,
                    "pitch_deg": sol.pitch_deg,
                },
            )
            self._set_state(ALIGNED, "aligned")
        else:
            log.debug("refined: heading %.4f deg (sigma %.4f deg)", sol.heading_deg, sol.heading_sigma_deg)

    def _under_way_window(
        self, allb: ImuBlock, k: int, wn: int, base: int, event: MotionEvent | None = None
    ) -> bool:
        """Window ``k`` of ``allb`` to the start under way (engine.under_way) when nothing is
        aligned and the aiding says the base moves; its hand-over starts the navigator.
        False: the window goes the usual way (the start under way not wanted, or given up)."""
        uw = self.under_way
        self._sync_window_length()
        if uw is None or self.nav is not None or self.state.publishes_heading:
            return False
        was = uw.active
        t_end = float(allb.t_s[(k + 1) * wn - 1])
        if not uw.takes(t_end):
            if was:
                self._sync_window_length()
                self._set_state(WAITING, "alignment under way given up: the still methods")
            return False
        self._sync_window_length()  # starting: the still methods' window restarts, shorter
        count = base + (k + 1) * wn
        h = uw.window(allb.select(slice(k * wn, (k + 1) * wn)), event)
        self._sync_window_length()
        if h is None:
            self._set_state(DaemonState.ALIGNING_UNDER_WAY, self._under_way_why())
            return False  # the north finder takes it too (UnderWayStart.gyrocompass_handover)
        self.solution = h.solution
        self.alignments += 1
        self.start_info.kind = START_UNDER_WAY
        self.realign.navigator_started()
        mode = NavigationMode(
            self.nav_options, h.solution, count, t_end, under_way=(h.site, h.velocity_ned_mps)
        )
        self._install(mode, count, t_end, BaseMotion.MOVING)
        return True

    def _sync_window_length(self) -> None:
        """The north finder's window: shorter while aligning under way
        (engine.under_way.first_window_s: a first heading sooner,
        UnderWayStart.takes_first_answer), else the configured one. A change restarts the
        aligner (its data was not in place, or was under way)."""
        uw = self.under_way
        short = uw is not None and uw.active
        if short == self._short_window:
            return
        self._short_window = short
        o = self.options
        duration_s = max(first_window_s(o.duration_s) if short else o.duration_s, self.needs.min_duration_s)
        self.aligner.bind(
            WindowContext(self.rate_hz, o.window_s, duration_s, o.max_rate_dps, o.max_vibration_mg)
        )
        self.needed_samples = max(1, int(round(duration_s * self.rate_hz)))
        self.aligner.reset()
        self.aligned_samples = 0
        self._since_solve = 0

    def _under_way_why(self) -> str:
        """The state reason while aligning under way: the fit's progress."""
        e = None if self.under_way is None else self.under_way.last_estimate
        if e is None:
            return "aligning under way"
        sigma_deg = math.degrees(e.heading_sigma_rad)
        return f"aligning under way: {e.duration_s:.0f} s, heading sigma {sigma_deg:.2f} deg"

    def _under_way_follow(
        self, allb: ImuBlock, k: int, wn: int, base: int, event: MotionEvent | None = None
    ) -> None:
        """Aligned under way: window ``k`` to the fit, which goes on while the navigator is
        under way; a better fit restarts the navigator where it stands, at its velocity
        (engine.under_way, FOLLOW_EVERY_WINDOWS)."""
        uw, nm = self.under_way, self.nav
        if uw is None or nm is None or not uw.following:
            return
        if nm.in_place:
            uw.stop("stopped: the navigator goes on in place")
            return
        s = nm.snapshot
        sol = uw.follow(
            allb.select(slice(k * wn, (k + 1) * wn)),
            s.heading_rad,
            s.heading_sigma_rad,
            event,
            self._speed_corrected,
        )
        if sol is None:
            return
        count, t_end = base + (k + 1) * wn, float(allb.t_s[(k + 1) * wn - 1])
        self.solution = sol
        site = Site(s.latitude_rad, s.longitude_rad, self.site.height_m)
        v = np.asarray(s.velocity_ned_mps, dtype=float)
        mode = NavigationMode(self.nav_options, sol, count, t_end, previous=nm, under_way=(site, v))
        self._install(mode, count, t_end, BaseMotion.MOVING)

    def _start_navigation(self, count: int, t_s: float) -> None:
        """Navigation on and just aligned: a navigator from the solution at sample ``count``
        (data time ``t_s``); the aligner goes on with the data it has (the standing
        refinement, :class:`~gyroservice.engine.realignment.RealignMode`)."""
        if not self._navigation_on or self.nav is not None or self.state != ALIGNED or self.solution is None:
            return
        self.realign.navigator_started()
        uw = self.under_way
        h = None if uw is None else uw.gyrocompass_handover(self.solution, t_s)
        if h is not None:  # aligning under way, and the north finder was first: at the fit's velocity
            self.start_info.kind = START_UNDER_WAY
            mode = NavigationMode(
                self.nav_options, self.solution, count, t_s, under_way=(h.site, h.velocity_ned_mps)
            )
        else:
            mode = NavigationMode(self.nav_options, self.solution, count, t_s)
        self._install(mode, count, t_s, None)
        s = mode.snapshot
        log.info(
            "navigating from the alignment: heading %.3f deg (sigma %.3f deg)",
            math.degrees(s.heading_rad),
            math.degrees(s.heading_sigma_rad),
            extra={"event": "navigating", "heading_sigma_deg": math.degrees(s.heading_sigma_rad)},
        )
        self._mark(count)

    def heave_status(self) -> dict[str, Any] | None:
        """The ``heave`` block of the status JSON (None: the heave filter is off): the band
        (s), the settling time (s), the data since the filter started (s), whether it has
        settled, and the motion of the last sample at the reference point (heave and surge,
        sway in m, heave rate in m/s; signs in gyroservice.engine.heave), None before it runs."""
        hf = self.heave
        if hf is None:
            return None
        mb = self._motion_block
        m = None if mb is None else mb.at(-1)
        return {
            "period_min_s": hf.options.period_min_s,
            "period_max_s": hf.options.period_max_s,
            "settle_s": round(hf.settle_s, 1),
            "running_s": round(hf.samples / self.rate_hz, 1) if mb is not None else None,
            "settled": bool(m is not None and m.settled),
            "heave_m": None if m is None else round(m.heave_m, 3),
            "heave_rate_mps": None if m is None else round(m.heave_rate_mps, 3),
            "surge_m": None if m is None else round(m.surge_m, 3),
            "sway_m": None if m is None else round(m.sway_m, 3),
        }

    def mounting_status(self) -> dict[str, Any]:
        """The ``mounting`` block of the status JSON: the offsets (deg), the lever arm (m,
        vessel FRD), where the reference point is from the IMU (NED, m: C_v^n r) and,
        navigating, its velocity (NED, m/s: the IMU's + C_v^n (w_v x r))."""
        mo = self.mounting
        out: dict[str, Any] = {
            "roll_deg": math.degrees(mo.roll_rad),
            "pitch_deg": math.degrees(mo.pitch_rad),
            "heading_deg": math.degrees(mo.heading_rad),
            "lever_arm_m": list(mo.lever_arm_v_m),
            "reference_offset_ned_m": None,
            "reference_velocity_ned_mps": None,
        }
        C_vn, w = self.snapshot.C_nb, self._w_nv_v_rad_s
        if C_vn is not None:
            out["reference_offset_ned_m"] = [round(float(c), 4) for c in mo.reference_offset_ned_m(C_vn)]
        if self.nav is not None and C_vn is not None:
            v = np.asarray(self.nav.snapshot.velocity_ned_mps, dtype=float)
            if w is not None:
                v = mo.reference_velocity_ned_mps(v, C_vn, np.asarray(w))
            out["reference_velocity_ned_mps"] = [round(float(c), 4) for c in v]
        return out

    def navigation_status(self) -> dict[str, Any]:
        """The ``navigation`` block of the status JSON."""
        out = {"enabled": self._navigation_on, "active": False, **self.realign.status()}
        if self.nav is not None:
            out.update(self.nav.status())
        out["start"] = self.start_info.kind
        out["first_heading_t_s"] = self.start_info.as_dict()["first_heading_t_s"]
        out["under_way"] = None if self.under_way is None else self.under_way.status()
        return out

    # ---------------------------------------------------------------- navigating
    def _install(self, mode: NavigationMode, count: int, t_s: float, verdict: BaseMotion | None) -> None:
        """``mode`` becomes the navigator at sample ``count`` (its state there): the
        follower anchored there, the published attitude its own."""
        self.nav = mode
        self._since_solve = 0
        s = mode.snapshot
        if self._follower is not None:
            self._anchors.append((count, s.C_bn.T))
        self._fix = Snapshot(
            heading_rad=s.heading_rad,
            roll_rad=s.roll_rad,
            pitch_rad=s.pitch_rad,
            yaw_rad=s.heading_rad,
            sigma_rad=s.heading_sigma_rad,
        )
        self._set_state(*mode.state_for(verdict or self.base_motion or BaseMotion.STILL, t_s))

    def _navigate_window(self, win: ImuBlock, event: MotionEvent | None, count: int, t_s: float) -> None:
        """One classifier window while navigating (``event``: the classifier's, None when
        still); ``count`` / ``t_s``: sample count and data time at its end."""
        verdict = BaseMotion.STILL if event is None else event.verdict
        nm = self.nav
        assert nm is not None
        if event is not None and verdict is BaseMotion.MOVING and nm.nav.motion is not BaseMotion.MOVING:
            self.motion_events += 1
            self.last_motion_reason = event.reason
        s = nm.window(win, verdict)
        if nm.candidate is not None:
            adopted = self._candidate_window(nm, win, verdict, count, t_s)
            if adopted is not nm:
                nm, s = adopted, adopted.snapshot
        verdict = (
            nm.nav.motion or verdict
        )  # a cruise the classifier calls still, or any window under way, is moving
        if s is not None:  # else a still window waiting for its pass: the follower carries the last one
            if self._follower is not None:
                self._anchors.append((count, s.C_bn.T))
            self._fix = Snapshot(
                heading_rad=s.heading_rad,
                roll_rad=s.roll_rad,
                pitch_rad=s.pitch_rad,
                yaw_rad=s.heading_rad,
                sigma_rad=s.heading_sigma_rad,
            )
        state, reason = nm.state_for(verdict, t_s)
        if not nm.in_place and state is DaemonState.NAVIGATING:
            reason = self._under_way_reason(reason, t_s)
        elif nm.in_place:
            self._no_speed_logged = False
        self._set_state(state, reason)
        if self.realign.ask(nm.sigma_exceeded, nm.snapshot.heading_sigma_rad, nm.start_sigma_rad, len(win)):
            self.aligner.reset()
            self.aligned_samples = 0
        if self.realign.mode is not RealignMode.NONE:
            self._realign_window(win, event, verdict, count, t_s)

    def _candidate_window(
        self, nm: NavigationMode, win: ImuBlock, verdict: BaseMotion, count: int, t_s: float
    ) -> NavigationMode:
        """The waiting candidate navigator takes the window too; it is dropped when the unit
        has gone under way, adopted (the navigator from now on) once due. Returns the
        navigator that publishes after this window."""
        cand, due, what = nm.candidate  # type: ignore[misc]
        cand.window(win, verdict)
        if not nm.in_place:
            nm.candidate = None
            self.realign.dropped()
            log.info(
                "%s dropped: the unit went under way within %.0f s of its solve (its data may hold the "
                "departure)",
                "refinement" if what is RealignMode.REFINE else f"re-alignment ({what.value})",
                REFINE_HOLD_S,
                extra={"event": "refinement_dropped"},
            )
            return nm
        if count < due:
            return nm
        nm.candidate = None
        cand.flush()
        cand.in_place, cand.home_rad = True, nm.home_rad
        s = cand.snapshot
        self.solution = cand.solution
        self.realign.adopted(what)
        if what is RealignMode.REFINE:
            log.debug(
                "refined while navigating: heading %.4f deg (sigma %.4f deg; the navigator had %.4f deg)",
                math.degrees(s.heading_rad),
                math.degrees(s.heading_sigma_rad),
                math.degrees(nm.snapshot.heading_sigma_rad),
            )
        else:
            log.info(
                "re-aligned (%s): heading %.3f deg (sigma %.3f deg; the navigator had %.3f deg)",
                what.value,
                math.degrees(s.heading_rad),
                math.degrees(s.heading_sigma_rad),
                math.degrees(nm.snapshot.heading_sigma_rad),
                extra={
                    "event": "realigned",
                    "heading_deg": math.degrees(s.heading_rad),
                    "heading_sigma_deg": math.degrees(s.heading_sigma_rad),
                },
            )
        self._install(cand, count, t_s, verdict)
        return cand

    def _realign_window(
        self, win: ImuBlock, event: MotionEvent | None, verdict: BaseMotion, count: int, t_s: float
    ) -> None:
        """A window for the standing refinement or a re-alignment: the aligner takes what it
        accepts (a window it does not take restarts a method that needs an unbroken still
        run); with enough data its solution is judged (:meth:`Realignment.judge`) and, when
        taken, a navigator from it waits ``REFINE_HOLD_S`` beside the published one."""
        nm = self.nav
        assert nm is not None
        needs = self.needs
        refine = self.realign.mode is RealignMode.REFINE
        if not nm.in_place or (refine and verdict is BaseMotion.MOVING):
            # the aligner is for a still or swaying base where the unit stands: motion, or being
            # under way whatever the classifier says, starts it over (the navigator carries the
            # heading; an aligner under way would carry the speed error v_N / (R W cos L))
            if self.aligned_samples:
                self.aligner.reset()
                self.aligned_samples = 0
                self._since_solve = 0
            return
        taken = needs.takes(verdict)
        if needs.through_motion:
            self.aligner.update_window(
                win, verdict, provisional=bool(event is not None and event.provisional)
            )
        elif taken:
            self.aligner.update(win)
        else:
            self.aligner.reset()
            self.aligned_samples = 0
        if not taken:
            return
        self.aligned_samples += len(win)
        self._since_solve += len(win)
        if self.aligned_samples < self.needed_samples or (
            refine
            and not self.realign.refine_due(
                self.aligned_samples,
                self._since_solve,
                nm.candidate is not None,
                nm.snapshot.heading_sigma_rad,
                nm.refine_sigma_rad,
            )
        ):
            return
        self._since_solve = 0
        if refine:
            nm.refine_sigma_rad = nm.snapshot.heading_sigma_rad
        try:
            sol = self.aligner.solution()
        except AlignmentError as exc:
            if not needs.self_paced:
                self.alignment_errors += 1
                log.warning("re-alignment failed: %s; restarting it", exc)
                self.aligner.reset()
                self.aligned_samples = 0
            return

        def nav_now() -> tuple[
            np.ndarray, float
        ]:  # the navigator's state at this sample (waiting still windows in)
            nm.flush()
            return nm.snapshot.C_bn, nm.snapshot.heading_sigma_rad

        sol = self._speed_corrected(sol)
        what = self.realign.judge(
            sol,
            nm.snapshot.heading_sigma_rad,
            nav_now,
            under_way=not nm.in_place or self._under_way_by_aiding(t_s),
        )
        if what is not None:  # a navigator from ``sol`` waits beside the published one (REFINE_HOLD_S)
            cand = NavigationMode(self.nav_options, sol, count, t_s, previous=nm)
            nm.candidate = (cand, count + max(1, int(round(REFINE_HOLD_S * self.rate_hz))), what)

    # ---------------------------------------------------------------- through motion
    def _window_through(
        self, win: ImuBlock, event: MotionEvent | None, t_s: float, count: int | None = None
    ) -> None:
        """An aligner that keeps going through motion (``needs.through_motion``, e.g.
        two-position: it segments the stream itself into positions and turns) gets every
        window with its verdict. A window it does not take shows as MOTION (nothing
        published) but does not restart it. On the others a solution is tried; for a
        ``self_paced`` aligner its "not yet" keeps ALIGNING and is not an alignment error.
        realign_interval_s does not apply. ``count``: the sample count at the window's end."""
        verdict = BaseMotion.STILL if event is None else event.verdict
        if event is not None and event.provisional:
            self.aligner.update_window(win, verdict, provisional=True)
        else:
            self.aligner.update_window(win, verdict)
        if event is not None and not self.needs.takes(verdict):
            reason = self._motion_reason(event)
            self.motion_events += 1
            self.last_motion_reason = reason
            self._since_solve = 0
            self._C_nb = None
            self._fix, self._rate_rad_s = Snapshot(), None
            if self.state != MOTION:
                log.info(
                    "%s: motion (%s)",
                    self.aligner.name,
                    reason,
                    extra={"event": "motion", "reason": reason, "t_s": t_s},
                )
            self._set_state(MOTION, reason)
            return
        if self.state in (WAITING, MOTION):
            self._set_state(
                ALIGNING, f"{'stationary' if event is None else verdict.value} ({self.aligner.name})"
            )
        self.aligned_samples += len(win)
        self._since_solve += len(win)
        if self.state == ALIGNED and self._since_solve < self.refine_samples:
            return
        if not self.needs.self_paced:
            if self.aligned_samples >= self.needed_samples:
                self._solve(count)
            return
        try:
            self.aligner.solution()  # cheap (ms); _solve below recomputes the same solution
        except AlignmentError as exc:
            self._since_solve = 0
            if self.state == ALIGNED:  # e.g. the aligner saw a turn start below the monitor's limits
                self._C_nb = None
                self._fix, self._rate_rad_s = Snapshot(), None
            if self.state is not RESTORED:  # the restored heading stays out until the alignment's
                self._set_state(ALIGNING, f"{self.aligner.name}: {exc}")
            return
        self._solve(count)

    def _quiet(self, events: dict[float, MotionEvent], starts: list[float], k: int, done: int) -> int:
        """Through motion, aligned, navigation off: the end of the run of STILL windows from
        window ``k`` that ask for nothing (no refinement due in any): ``k`` if none."""
        if self.state != ALIGNED or self._navigation_on or not self.needs.takes(BaseMotion.STILL):
            return k
        wn = self.monitor.window_n
        j = k
        while (
            j < done
            and starts[j] not in events
            and self._since_solve + (j - k + 1) * wn < self.refine_samples
        ):
            j += 1
        return j

    def _quiet_run(self, allb: ImuBlock, k: int, j: int) -> int:
        """Windows ``k`` to ``j`` (from :meth:`_quiet`) to the aligner in one call
        (:meth:`~gyroservice.aligners.base.Aligner.update_still_run`): the state is what
        :meth:`_window_through` one by one leaves (nothing is decided in them, so the view
        marked before them holds: no marks). Returns ``j``."""
        wn = self.monitor.window_n
        self.aligner.update_still_run(allb.select(slice(k * wn, j * wn)), j - k)
        self.aligned_samples += (j - k) * wn
        self._since_solve += (j - k) * wn
        return j

    # ---------------------------------------------------------------- speed correction
    def _under_way_by_aiding(self, t_s: float) -> bool:
        """Whether the aiding's speed at data time ``t_s`` (over ground, or through water)
        says the unit is under way (above ``UNDER_WAY_MPS``)."""
        speed = self.speed_aiding.speed_mps(t_s)
        return speed is not None and speed > UNDER_WAY_MPS

    def _speed_corrected(self, sol: Solution) -> Solution:
        """``sol`` corrected for the speed (gyroservice.engine.speed_correction) when the
        aiding says the unit is under way; else as it is (in place: nothing to correct)."""
        t_s = self.last_t_s
        if t_s is None or not self._under_way_by_aiding(t_s):
            return sol
        corr = self.speed_aiding.correction(float(sol.euler_rad[2]), t_s)
        if corr is None:  # pragma: no cover - a fresh speed always gives a correction
            return sol
        self.speed_corrections += 1
        log.log(
            logging.INFO if self.speed_corrections == 1 else logging.DEBUG,
            "speed correction of the %s solution: %.3f deg (from the %s, v_N %.2f m/s, sigma %.3f deg)",
            sol.method_used or sol.method,
            math.degrees(corr.correction_rad),
            corr.source.replace("_", " "),
            corr.v_north_mps,
            math.degrees(corr.sigma_rad),
            extra={"event": "speed_correction", **corr.as_dict()},
        )
        return corrected_solution(sol, corr)

    def _under_way_reason(self, reason: str, t_s: float) -> str:
        """The reason shown while the navigator is under way: ``reason`` when the aiding
        gives a speed, else :data:`UNDER_WAY_NO_SPEED` (in the journal once per passage):
        no new solution can be had until it gets one or stops."""
        if self.speed_aiding.speed_mps(t_s) is not None:
            return reason
        if not self._no_speed_logged:
            self._no_speed_logged = True
            log.info(
                "%s (%s): the navigator's heading continues, no new alignment",
                UNDER_WAY_NO_SPEED,
                reason,
                extra={"event": "under_way_no_speed"},
            )
        return UNDER_WAY_NO_SPEED

    def _set_state(self, state: DaemonState, reason: str) -> None:
        uw = self.under_way
        if uw is not None and uw.active and not state.publishes_heading and state is not FAULT:
            # aligning under way: the north finder's own waiting states are part of it
            if state is not DaemonState.ALIGNING_UNDER_WAY:
                reason = f"{self._under_way_why()}; the north finder: {reason}"
            state = DaemonState.ALIGNING_UNDER_WAY
        if self.state is RESTORED and state is not RESTORED and self.hot_start is not None:
            self._restored_ends(state, reason)
        changed = state != self.state
        self.state, self.state_reason = state, reason
        if changed:
            log.info("state %s (%s)", state, reason, extra={"event": "state", "state": state})
            if self._on_state is not None:
                self._on_state(state, reason)

    # ---------------------------------------------------------------- hot start
    def arm_hot_start(self, hot: HotStart | Callable[[float], HotStart]) -> None:
        """Check a saved solution against the data from the first sample on
        (:mod:`gyroservice.engine.hot_start`): ``hot``, or ``hot(t_s)`` made at the first
        sample (data time ``t_s``: the outage ends there); one WARNING when it is refused
        before any data."""
        if not isinstance(hot, HotStart):
            if self.start_info.first_sample_t_s is None:
                self._make_hot = hot
                return
            hot = hot(self.start_info.first_sample_t_s)
        self.hot_start = hot
        self.start_info.hot_start = hot.account
        if hot.done:
            log.warning(
                "hot start: the saved state is not restored: %s",
                hot.reason,
                extra={"event": "hot_start_refused", "reason": hot.reason},
            )

    def saved_solution(self, identity: str, wall_utc_s: float | None) -> SavedSolution | None:
        """The solution worth keeping for a hot start (None: none now): ALIGNED (the unit in
        place, navigating or not), its sigma within ``degraded_sigma_deg``, the base not moving;
        in the IMU's axes."""
        sol, f, C_nb = self.solution, self._fix, self._C_nb
        if self.state is not ALIGNED or sol is None or C_nb is None or f.sigma_rad is None:
            return None
        if f.sigma_rad > math.radians(self.options.degraded_sigma_deg) or self.last_t_s is None:
            return None
        if self.base_motion is BaseMotion.MOVING or (self.nav is not None and not self.nav.in_place):
            return None
        return SavedSolution.from_attitude(
            C_nb,
            f.sigma_rad,
            math.radians(sol.tilt_sigma_deg),
            sol.gyro_bias_ned_dph,
            sol.accel_bias_ned_ug,
            self.site,
            self.last_t_s,
            wall_utc_s,
            identity,
            self.method_used,
        )

    def _t_at(self, count: int) -> float:
        """Data time (s) of the sample at count ``count`` (counted back from the latest)."""
        last = self.last_t_s if self.last_t_s is not None else 0.0
        return last - (self.samples_in - count) / self.rate_hz

    def _hot_window(self, win: ImuBlock, event: MotionEvent | None, count: int) -> None:
        """One classifier window for the hot start's check (before the window's own step):
        restore, keep, or drop the restored heading."""
        hot = self.hot_start
        assert hot is not None
        moving = None
        if event is not None and event.verdict is BaseMotion.MOVING and not event.provisional:
            moving = event.reason
        was_restored = hot.restored
        verdict = hot.window(win, moving)
        if verdict is HotStartVerdict.PENDING:
            return
        if not was_restored:
            if verdict is HotStartVerdict.AGREES and self.state in (WAITING, ALIGNING):
                self._restore(hot, count)
                return
            if verdict is HotStartVerdict.AGREES:  # the alignment came first
                hot.finish("not restored", f"state {self.state.value} before the check ended")
                return
            log.warning(
                "hot start: the saved state is not restored: %s",
                hot.reason,
                extra={"event": "hot_start_refused", "reason": hot.reason},
            )
            return
        if verdict is HotStartVerdict.REFUSED and self.state is RESTORED:
            log.warning(
                "restored heading dropped: %s",
                hot.reason,
                extra={"event": "restored_dropped", "reason": hot.reason},
            )
            self._C_nb = None
            self._fix, self._rate_rad_s = Snapshot(), None
            if self._follower is not None:
                self._anchors.append((count, None))
            self._set_state(ALIGNING, f"restored heading dropped: {hot.reason}")

    def _restore(self, hot: HotStart, count: int) -> None:
        """Publish the saved solution from sample ``count`` on (RESTORED, estimated)."""
        s = hot.saved
        C_nb = s.C_nb
        roll, pitch, yaw = s.euler_rad
        self._C_nb = C_nb
        self._fix = Snapshot(
            heading_rad=yaw, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw, sigma_rad=hot.sigma_rad
        )
        if self._follower is not None:
            self._anchors.append((count, C_nb))
        self.start_info.kind = START_RESTORED
        t_s = self._t_at(count)
        self.start_info.heading_at(t_s)
        age = hot.age_s or 0.0
        log.info(
            "restored: heading %.3f deg (sigma %.3f deg, grown for %.0f s off), checked over %.1f s of data",
            math.degrees(yaw),
            math.degrees(hot.sigma_rad),
            age,
            hot.last.get("checked_s", 0.0),
            extra={
                "event": "restored",
                "heading_deg": math.degrees(yaw),
                "heading_sigma_deg": math.degrees(hot.sigma_rad),
                "age_s": age,
            },
        )
        self._set_state(RESTORED, f"restored from the saved state ({age:.0f} s old): estimated until aligned")

    def _restored_ends(self, state: DaemonState, reason: str) -> None:
        """Leaving RESTORED for ``state``: ALIGNED is :meth:`_confirm_restored`'s; anything
        else drops the restored heading (its publishing ends with the state)."""
        hot = self.hot_start
        assert hot is not None
        if hot.done or state is ALIGNED:
            return
        hot.finish("dropped", reason)
        log.warning(
            "restored heading dropped: %s", reason, extra={"event": "restored_dropped", "reason": reason}
        )

    def _confirm_restored(self, sol: Solution) -> None:
        """The first alignment after a restore: it confirms the restored heading, or replaces
        it when they differ by more than 3 sigma (a WARNING); the alignment's is published."""
        hot, f = self.hot_start, self._fix
        if hot is None or hot.done or f.heading_rad is None:
            return
        yaw = sol.euler_rad[2]
        d = (yaw - f.heading_rad + math.pi) % (2.0 * math.pi) - math.pi
        s_sol = math.radians(sol.heading_sigma_deg)
        bound = 3.0 * math.hypot(f.sigma_rad or 0.0, s_sol)
        hot.account["alignment_difference_deg"] = round(math.degrees(d), 4)
        if abs(d) > bound:
            why = (
                f"the alignment differs by {math.degrees(d):+.3f} deg, "
                f"over 3 sigma ({math.degrees(bound):.3f} deg)"
            )
            hot.finish("replaced", why)
            log.warning(
                "restored heading dropped: %s", why, extra={"event": "restored_dropped", "reason": why}
            )
        else:
            hot.finish("confirmed")
            log.info(
                "restored heading confirmed by the alignment (%+.3f deg, within %.3f deg)",
                math.degrees(d),
                math.degrees(bound),
                extra={"event": "restored_confirmed"},
            )

    # ---------------------------------------------------------------- views
    @property
    def progress(self) -> float:
        if self.state.publishes_heading and self.state is not RESTORED:
            return 100.0
        if self.state in (WAITING, MOTION):
            return 0.0
        return min(100.0, 100.0 * self.aligned_samples / self.needed_samples)

    def rejects(self) -> dict[str, int]:
        # copy() first: atomic under the GIL, so a reader thread (demo, tests) never iterates
        # a counter the daemon thread is adding a reason to
        if self.driver is None:
            return {}
        return {str(k): int(v) for k, v in self.driver.stats.rejects.copy().items()}
