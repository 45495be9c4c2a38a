"""The navigator: mechanisation + error-state filter + measurements behind one streaming
interface, for the daemon and for replay.

    nav = Navigator(site, solution, profile, rate_hz, NavigatorOptions())
    nav.set_motion(BaseMotion.MOVING)      # the classifier's verdict on the last window
    nav.update(block)                      # IMU samples (ImuBlock), any block size
    nav.aid(SpeedCourse(...))              # aiding records, stamped on the IMU clock
    snap = nav.state()                     # NavSnapshot: heading, sigma, velocity, ...

The covariance is propagated every ``1 / propagation_rate_hz`` of data; the
pseudo-measurements the motion verdict allows (ZUPT while still, zero mean displacement
while swaying) and the height hold are applied at those epochs. An aiding record is
applied as soon as the IMU data has reached its time stamp (a record from the future
waits in a bounded queue), against the estimate at its own time (a ring of the last
epochs), or rejected as stale past ``max_aid_age_s``. Memory is O(1).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator

from ..aiding.records import AidingRecord, Position, SpeedCourse, WaterSpeed
from ..aligners.base import Solution
from ..constants import RAD_PER_DEG, S_PER_H
from ..earth import Site, radii_m
from ..ranges import Bounded
from ..samples import ImuBlock
from ..state import BaseMotion
from . import measurements as meas
from .filter import (
    ANCHOR,
    BA,
    BG,
    BIAS_DRIFT_PER_INSTABILITY,
    CURRENT,
    GM_SIGMA_PER_ALLAN_PEAK,
    HEADING_AND_GYRO,
    PHI,
    POS,
    SG,
    VEL,
    WA,
    WG,
    ErrorStateFilter,
    NoiseModel,
    initial_state,
)
from .mechanisation import History, Mechanisation

if TYPE_CHECKING:  # the config imports NavigatorOptions from here
    from ..sensor_profile import SensorProfile

log = logging.getLogger("gyroservice.nav")
#: the measurement kinds that may re-acquire: (option, covariance block of the offset, of the drift)
_REACQUIRE = {
    "position": ("position_reacquire_after", POS, VEL),
    "speed_course": ("speed_course_reacquire_after", VEL, None),
}


class NavigatorOptions(BaseModel):
    """Navigation options (units in the names; every number bounded)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    #: attitude / velocity / position update rate (coning and sculling sums in between)
    major_rate_hz: Annotated[float, Bounded(10.0, 1000.0, "Hz")] = 100.0
    #: samples are integrated in batches of at least this much data (the state lags by
    #: up to this; 0: every block at once). Per-call overhead bounds the cost of tiny blocks.
    batch_s: Annotated[float, Bounded(0.0, 1.0, "s")] = 0.02
    #: covariance propagation and pseudo-measurement rate
    propagation_rate_hz: Annotated[float, Bounded(0.1, 50.0, "Hz")] = 1.0
    #: a measurement is used when its innovation's chi-square is below this quantile
    gate_probability: Annotated[float, Bounded(0.9, 0.999999, "")] = 0.9999
    zupt: bool = True
    zupt_sigma_mps: Annotated[float, Bounded(1e-4, 1.0, "m/s")] = 0.01
    sway_displacement: bool = True
    sway_displacement_sigma_m: Annotated[float, Bounded(0.01, 100.0, "m")] = 2.0
    height_hold: bool = True
    height_hold_sigma_m: Annotated[float, Bounded(0.01, 1000.0, "m")] = 2.0
    speed_course: bool = True
    sog_sigma_mps: Annotated[float, Bounded(0.001, 10.0, "m/s")] = 0.1
    cog_sigma_deg: Annotated[float, Bounded(0.01, 45.0, "deg")] = 1.0
    position: bool = True
    #: used when a fix carries no sigma of its own
    position_sigma_m: Annotated[float, Bounded(0.1, 1000.0, "m")] = 5.0
    #: re-acquisition: after this many consecutive fixes, each rejected by the gate but all
    #: agreeing with each other (an offset and a drift, measurements.Reacquisition), the
    #: estimate is taken to be off (a long outage): the position and velocity covariance is
    #: inflated by the offset and drift found, and the fix used. 0: never; else at least 3
    position_reacquire_after: Annotated[int, Bounded(0, 1000, "")] = 10
    #: the same for SOG/COG (inflates the velocity covariance). 0 (the default): never. A
    #: free-inertial velocity error is Schuler-bounded; SOG consistently beyond its gate is
    #: more likely a faulty source than drift, and accepting it pulls the heading. Fixes
    #: that re-acquire inflate the velocity too, so SOG is then accepted again.
    speed_course_reacquire_after: Annotated[int, Bounded(0, 1000, "")] = 0
    #: the consecutive rejected records of one re-acquisition span at most this much data
    reacquire_window_s: Annotated[float, Bounded(1.0, 3600.0, "s")] = 60.0
    water_speed: bool = True
    stw_sigma_mps: Annotated[float, Bounded(0.001, 10.0, "m/s")] = 0.1
    #: prior sigma of the water current (north, east) the speed log's reference moves with
    current_sigma_mps: Annotated[float, Bounded(0.0, 10.0, "m/s")] = 0.5
    #: how fast the current may change (random walk: this much in an hour)
    current_change_mps_per_h: Annotated[float, Bounded(0.0, 10.0, "m/s")] = 0.2
    #: an aiding record older than this (IMU clock) is rejected
    max_aid_age_s: Annotated[float, Bounded(0.0, 10.0, "s")] = 1.5
    #: records from the future (waiting for the IMU data) kept at most
    aid_queue_length: Annotated[int, Bounded(1, 10_000, "")] = 64
    #: the time in which a bias drifts most of the way (2.5 x its instability) from its
    #: value at the alignment (filter.NoiseModel)
    bias_drift_time_s: Annotated[float, Bounded(1.0, 1e7, "s")] = 300.0
    #: correlation time of the bias wander states (filter: Gauss-Markov, Allan peak = the
    #: profile's bias instability at ~1.9 x this)
    bias_wander_time_s: Annotated[float, Bounded(10.0, 1e7, "s")] = 900.0
    initial_velocity_sigma_mps: Annotated[float, Bounded(1e-4, 100.0, "m/s")] = 0.05
    initial_position_sigma_m: Annotated[float, Bounded(0.01, 1e5, "m")] = 10.0
    #: start the heading/tilt errors correlated with the biases, as a still gyrocompass leaves them
    gyrocompass_correlation: bool = True

    @field_validator("position_reacquire_after", "speed_course_reacquire_after")
    @classmethod
    def _reacquire_needs_three(cls, v: int) -> int:
        if v in (1, 2):
            raise ValueError(f"{v} is neither 0 (never) nor 3..1000 (an offset and a drift are fitted)")
        return v


@dataclass(frozen=True)
class NavSnapshot:
    """The navigation state at ``t_s`` (IMU clock): attitude (C_bn NED -> body FRD, Euler
    angles rad, heading in [0, 2 pi)), 1-sigma heading and tilt (rad), velocity NED
    (m/s), position (rad, m) with its horizontal 1-sigma (m), rate of turn (rate of change
    of heading, rad/s), the bias compensation in use (body), the water current's estimate
    (north, east, m/s), the last motion verdict, and the measurement counters per kind."""

    t_s: float
    C_bn: np.ndarray
    heading_rad: float
    roll_rad: float
    pitch_rad: float
    heading_sigma_rad: float
    tilt_sigma_rad: float
    velocity_ned_mps: np.ndarray
    velocity_sigma_mps: float
    latitude_rad: float
    longitude_rad: float
    height_m: float
    position_sigma_m: float
    rate_of_turn_rad_s: float
    gyro_bias_body_rad_s: np.ndarray
    accel_bias_body_mps2: np.ndarray
    current_ne_mps: np.ndarray
    motion: BaseMotion | None
    counters: dict[str, dict[str, float]]


class Navigator:
    """Navigation from an alignment onward (see the module docstring).

    ``site``: the position at the alignment (and the height-hold reference);
    ``solution``: the alignment; ``profile``: the IMU's noise and bias figures;
    ``rate_hz``: the nominal IMU rate; ``t_s``: the IMU time of the solution (None: the
    first sample's interval start); ``v_ned_mps``: the velocity then (None: at rest, an
    alignment in place; an alignment under way gives its own)."""

    def __init__(
        self,
        site: Site,
        solution: Solution,
        profile: SensorProfile,
        rate_hz: float,
        options: NavigatorOptions | None = None,
        t_s: float | None = None,
        v_ned_mps: np.ndarray | None = None,
    ) -> None:
        self.options = opts = options or NavigatorOptions()
        self.site = site
        self.mech = Mechanisation(
            solution.C_bn,
            site.latitude_rad,
            site.longitude_rad,
            site.height_m,
            rate_hz,
            opts.major_rate_hz,
            v_ned_mps=v_ned_mps,
            t_s=t_s,
            history_s=opts.max_aid_age_s + 1.0,
        )
        init = initial_state(
            solution,
            profile,
            site.latitude_rad,
            opts.initial_velocity_sigma_mps,
            opts.initial_position_sigma_m,
            opts.gyrocompass_correlation,
            opts.current_sigma_mps,
        )
        self.mech.gyro_bias_rad_s = init.gyro_bias_body_rad_s.copy()
        self.mech.accel_bias_mps2 = init.accel_bias_body_mps2.copy()
        k = BIAS_DRIFT_PER_INSTABILITY
        self.kf = ErrorStateFilter(
            init.P0,
            NoiseModel(
                profile.gyro_arw_rad_sqrt_s,
                profile.accel_vrw_mps_sqrt_s,
                k * profile.gyro_bias_instability_rad_s,
                k * profile.accel_bias_instability_mps2,
                opts.bias_drift_time_s,
                opts.current_change_mps_per_h / np.sqrt(S_PER_H),
                GM_SIGMA_PER_ALLAN_PEAK * profile.gyro_bias_instability_rad_s,
                GM_SIGMA_PER_ALLAN_PEAK * profile.accel_bias_instability_mps2,
                opts.bias_wander_time_s,
            ),
        )
        self.wander_g_rad_s = np.zeros(3)  # the wander's estimates (body), decaying between updates
        self.wander_a_mps2 = np.zeros(3)
        self._bias_g = self.mech.gyro_bias_rad_s.copy()  # the constant parts
        self._bias_a = self.mech.accel_bias_mps2.copy()
        self.current_ne_mps = np.zeros(2)  # the water current's estimate
        self.counters = meas.Counters()
        self.motion: BaseMotion | None = None
        #: no MOVING verdict since the start: see _standing_consider
        self.moved = False
        major_hz = rate_hz / self.mech.group_n  # the major rate a whole number of samples gives
        self._epoch_groups = max(1, int(round(major_hz / opts.propagation_rate_hz)))
        self._epoch_start = 0  # mech.epochs at the last epoch
        self._queue: deque[AidingRecord] = deque()
        self._anchor: np.ndarray | None = None  # (lat, lon, h) held while swaying in place
        self._batch_n = max(1, int(round(opts.batch_s * rate_hz)))
        self._held: list[ImuBlock] = []
        self._held_n = 0
        self._reacquire = {
            kind: meas.Reacquisition(n, opts.reacquire_window_s, opts.gate_probability)
            for kind, (key, _, _) in _REACQUIRE.items()
            if (n := getattr(opts, key))
        }
        #: data time of the latest aiding record the filter used (None: none yet): what
        #: "aiding lost" is measured from (a received but rejected record does not count)
        self.last_accepted_t_s: float | None = None
        #: aiding records per record source ("n2k:129026", ...): [used, rejected] (gate,
        #: stale, or pushed out of the full queue); a kind switched off counts in neither
        self.aid_sources: dict[str, list[int]] = {}

    # ------------------------------------------------------------------ inputs
    def update(self, block: ImuBlock) -> None:
        """Integrate IMU samples; filter epochs fall where the data reaches them."""
        self._held.append(block)
        self._held_n += len(block)
        if self._held_n < self._batch_n:
            return
        if len(self._held) > 1:
            block = ImuBlock.concat(self._held)
        self._held, self._held_n = [], 0
        n = len(block)
        i = 0
        while i < n:
            todo = self._epoch_groups - (self.mech.epochs - self._epoch_start)
            take = min(n - i, max(1, self.mech.samples_to_epochs(todo)))
            sl = slice(i, i + take)
            self.mech.integrate(block.t_s[sl], block.gyro_rad_s[sl], block.accel_mps2[sl], block.valid[sl])
            i += take
            if self.mech.epochs - self._epoch_start >= self._epoch_groups:
                self._epoch()
        self._drain_queue()

    def update_still(self, block: ImuBlock) -> bool:
        """Several seconds of a still base (motion STILL) as one mechanisation pass: the
        filter's epochs (propagation, ZUPT, height hold, every ``1 / propagation_rate_hz``
        as in :meth:`update`) then run on the pass's stored sums and states with the
        corrections kept in the error state (open loop, ``x = Phi x`` between epochs) and
        fed back once at the pass's end. On a still base the navigation-frame rates are
        constant and the errors change little in a pass, so this keeps every ZUPT's
        information at a fraction of the cost (docs/design/navigation.md, "Still passes").

        Done only at an epoch (the state at a major epoch, the epoch count at its start),
        with whole epochs and no record waiting; else False and nothing taken (``update``
        it)."""
        m = self.mech
        k = self._epoch_groups
        if (
            self.motion is not BaseMotion.STILL
            or self._held
            or self._queue
            or m.pending
            or m.epochs != self._epoch_start
            or len(block) % (m.group_n * k)
            or m.sums.dt_s
        ):
            return False
        m.split_out = None
        m.integrate(
            block.t_s,
            block.gyro_rad_s,
            block.accel_mps2,
            block.valid,
            max_pass_s=len(block) / m.rate_hz + 1.0,
            split=k,
        )
        sp = m.split_out
        assert sp is not None
        m.split_out = None
        o = self.options
        hold = self._standing_consider()
        for e in range(len(sp.dt_s)):
            lat, h = float(sp.pos[e, 0]), float(sp.pos[e, 2])
            self.kf.propagate(sp.sums(e), sp.v_ned_mps[e], lat, h)
            if o.zupt:
                self._use_open(meas.zupt(sp.v_ned_mps[e], o.zupt_sigma_mps), consider=hold)
            if o.height_hold:
                self._use_open(meas.height_hold(h, self.site.height_m, o.height_hold_sigma_m))
        decay = np.exp(-float(sp.dt_s.sum()) / o.bias_wander_time_s)
        self.wander_g_rad_s *= decay
        self.wander_a_mps2 *= decay
        self._feedback(self.kf.take_correction())
        self._epoch_start = m.epochs
        return True

    def aid(self, record: AidingRecord) -> None:
        """An aiding record: applied now if the IMU data has reached its time, queued if not.
        A record with non-finite values is counted as received and rejected by its gate."""
        _kind(record)  # TypeError now, not later inside update()
        t_nav = self.mech.t_epoch_s
        if t_nav is not None and record.t_s <= t_nav:
            self._apply_aid(record)
            return
        if len(self._queue) >= self.options.aid_queue_length:
            old = self._queue.popleft()
            self.counters[_kind(old)].received += 1
            self.counters[_kind(old)].rejected += 1
            self._aid_outcome(old, False)
        self._queue.append(record)

    def set_motion(self, verdict: BaseMotion) -> None:
        """The motion classifier's verdict on the last window: still (ZUPT), swaying
        (zero mean displacement about an anchor taken now) or moving."""
        if verdict is BaseMotion.SWAYING and self._anchor is None and self.options.sway_displacement:
            self._propagate()
            self.kf.set_anchor()
            self._anchor = self._lla()
        elif verdict is not BaseMotion.SWAYING and self._anchor is not None:
            self.kf.drop_anchor()
            self._anchor = None
        self.motion = verdict
        self.moved = self.moved or verdict is BaseMotion.MOVING

    # ------------------------------------------------------------------ output
    def state(self) -> NavSnapshot:
        m = self.mech
        roll, pitch, heading = m.euler_rad()
        P = self.kf.P
        return NavSnapshot(
            t_s=float("nan") if m.t_epoch_s is None else m.t_epoch_s,
            C_bn=m.C_bn.copy(),
            heading_rad=heading,
            roll_rad=roll,
            pitch_rad=pitch,
            heading_sigma_rad=float(np.sqrt(P[2, 2])),
            tilt_sigma_rad=float(np.sqrt(max(P[0, 0], P[1, 1]))),
            velocity_ned_mps=m.v_ned_mps.copy(),
            velocity_sigma_mps=float(np.sqrt(max(P[3, 3], P[4, 4]))),
            latitude_rad=m.latitude_rad,
            longitude_rad=m.longitude_rad,
            height_m=m.height_m,
            position_sigma_m=float(np.sqrt(max(P[6, 6], P[7, 7]))),
            rate_of_turn_rad_s=m.rate_of_turn_rad_s,
            gyro_bias_body_rad_s=m.gyro_bias_rad_s.copy(),
            accel_bias_body_mps2=m.accel_bias_mps2.copy(),
            current_ne_mps=self.current_ne_mps.copy(),
            motion=self.motion,
            counters=self.counters.as_dict(),
        )

    # ------------------------------------------------------------------ internals
    def _lla(self) -> np.ndarray:
        return np.array([self.mech.latitude_rad, self.mech.longitude_rad, self.mech.height_m])

    def _propagate(self) -> None:
        m = self.mech
        if not m.sums.dt_s > 0:  # nothing integrated since the last propagation (records in a row)
            return
        sums = m.take_sums()
        self.kf.propagate(sums, m.v_ned_mps, m.latitude_rad, m.height_m)
        decay = np.exp(-sums.dt_s / self.options.bias_wander_time_s)
        self.wander_g_rad_s *= decay
        self.wander_a_mps2 *= decay
        self._compensate()

    def _compensate(self) -> None:
        self.mech.gyro_bias_rad_s = self._bias_g + self.wander_g_rad_s
        self.mech.accel_bias_mps2 = self._bias_a + self.wander_a_mps2

    def _standing_consider(self) -> np.ndarray | None:
        """The states zero velocity and zero mean displacement must not correct (a Schmidt
        consider update), or None: before the first motion, the heading and the gyro biases.
        On a base that has only stood or swayed, the heading and the east gyro bias are one
        observable combination (the aligner's floor): the linearised filter, its bias mapping
        C_nb moving with each heading correction, would otherwise find information that is not
        there (a KVH 1750-class unit: the heading walking 10 deg off while its sigma fell from
        10 to 2 deg in 30 min). There the standing refinement (daemon) brings the aligner's
        heading; after a turn the stops refine it (the turn makes the biases observable)."""
        return None if self.moved else HEADING_AND_GYRO

    def _epoch(self) -> None:
        self._propagate()
        self._epoch_start = self.mech.epochs
        o = self.options
        m = self.mech
        hold = self._standing_consider()
        if o.zupt and self.motion is BaseMotion.STILL:
            self._use(meas.zupt(m.v_ned_mps, o.zupt_sigma_mps), consider=hold)
        if self._anchor is not None:
            d = self._lla() - self._anchor
            rm, rn = radii_m(m.latitude_rad)
            self._use(
                meas.sway_displacement(
                    np.array([d[0] * (rm + m.height_m), d[1] * (rn + m.height_m) * np.cos(m.latitude_rad)]),
                    o.sway_displacement_sigma_m,
                ),
                consider=hold,
            )
        if o.height_hold:
            self._use(meas.height_hold(m.height_m, self.site.height_m, o.height_hold_sigma_m))
        self._drain_queue()

    def _drain_queue(self) -> None:
        t_nav = self.mech.t_epoch_s
        while self._queue and t_nav is not None and self._queue[0].t_s <= t_nav:
            self._apply_aid(self._queue.popleft())

    def _apply_aid(self, record: AidingRecord) -> None:
        o = self.options
        kind = _kind(record)
        if not getattr(o, kind):  # this kind is switched off: counted as received only
            self.counters[kind].received += 1
            return
        m = self.mech
        assert m.t_epoch_s is not None
        lla: np.ndarray | None = None  # (made only for a fix)
        if record.t_s >= m.t_epoch_s:
            v = m.v_ned_mps
        else:
            past = history_at(m.history, record.t_s) if m.t_epoch_s - record.t_s <= o.max_aid_age_s else None
            if past is None:  # older than the ring: stale
                self.counters[kind].received += 1
                self.counters[kind].rejected += 1
                self._aid_outcome(record, False)
                return
            v, lla = past
        self._propagate()
        if isinstance(record, SpeedCourse):
            used = self._use(
                meas.speed_course(v, record, o.sog_sigma_mps, o.cog_sigma_deg * RAD_PER_DEG), record.t_s
            )
        elif isinstance(record, Position):
            used = self._use(
                meas.position(self._lla() if lla is None else lla, record, o.position_sigma_m), record.t_s
            )
        else:
            used = self._use(meas.water_speed(m.C_bn, v, self.current_ne_mps, record, o.stw_sigma_mps))
        self._aid_outcome(record, used)

    def _aid_outcome(self, record: AidingRecord, used: bool) -> None:
        """Count an aiding record used or rejected under its source; a used one moves
        :attr:`last_accepted_t_s`."""
        c = self.aid_sources.get(record.source)
        if c is None:
            c = self.aid_sources[record.source] = [0, 0]
        if used:
            c[0] += 1
            last = self.last_accepted_t_s
            self.last_accepted_t_s = record.t_s if last is None or record.t_s > last else last
        else:
            c[1] += 1

    def _use(self, z: meas.Measurement, t_s: float | None = None, consider: np.ndarray | None = None) -> bool:
        """Gate (and re-acquire), update, feed back; count. ``t_s``: an aiding record's time."""
        c = self.counters[z.kind]
        c.received += 1
        S, d2 = self.kf.innovation(z.y, z.H, z.R)
        c.last_chi2 = d2
        reacq = self._reacquire.get(z.kind)
        if not math.isfinite(d2) or d2 > meas.chi2_threshold(self.options.gate_probability, len(z.y)):
            if reacq is None or t_s is None or not self._reacquired(z, reacq.rejected(t_s, z)):
                c.rejected += 1
                return False
            c.reacquired += 1
            S, _ = self.kf.innovation(z.y, z.H, z.R)
        elif reacq is not None:
            reacq.clear()
        self.kf.update(z.y, z.H, z.R, S, consider)
        c.used += 1
        self._feedback(self.kf.take_correction())
        return True

    def _use_open(self, z: meas.Measurement, consider: np.ndarray | None = None) -> bool:
        """Gate and update with the error state not fed back (:meth:`update_still`): the
        innovation is taken against the estimate corrected by ``x``. Counted as ``_use``;
        ``consider`` as there."""
        c = self.counters[z.kind]
        c.received += 1
        S, d2 = self.kf.innovation(z.y - z.H @ self.kf.x, z.H, z.R)
        c.last_chi2 = d2
        if not math.isfinite(d2) or d2 > meas.chi2_threshold(self.options.gate_probability, len(z.y)):
            c.rejected += 1
            return False
        self.kf.update(z.y, z.H, z.R, S, consider)
        c.used += 1
        return True

    def _feedback(self, x: np.ndarray) -> None:
        """Remove the estimated errors ``x`` from the state and the compensation."""
        m = self.mech
        m.correct(x[PHI], x[VEL], x[POS])
        self._bias_g = self._bias_g + x[BG]
        self._bias_a = self._bias_a + x[BA]
        self.wander_g_rad_s = self.wander_g_rad_s + x[WG]
        self.wander_a_mps2 = self.wander_a_mps2 + x[WA]
        self._compensate()
        m.gyro_scale = m.gyro_scale + x[SG]
        self.current_ne_mps = self.current_ne_mps - x[CURRENT]
        if self._anchor is not None:
            self._anchor = self._anchor - m.dpos_rad(x[ANCHOR])

    def _reacquired(self, z: meas.Measurement, found: meas.Offset | None) -> bool:
        """Inflate the covariance by the offset (and drift) a run of consistent rejected
        records found (None: no run yet): the offset's block by its squared size, the
        drift's (a fix's offset drifts at the velocity error) likewise; the correlations
        stay, so the attitude takes almost nothing of the jump."""
        if found is None:
            return False
        _, block, drift_block = _REACQUIRE[z.kind]
        P = self.kf.P
        i = np.arange(block.start, block.start + 2)
        P[i, i] += float(found.offset @ found.offset)
        if drift_block is not None:
            j = np.arange(drift_block.start, drift_block.start + 2)
            P[j, j] += float(found.drift_per_s @ found.drift_per_s)
        unit = "m" if z.kind == "position" else "m/s"
        log.warning(
            "%s re-acquired: the estimate was %.3g %s off the last %d records, which agree with each other "
            "(drift %.2g %s per s); covariance inflated, record used",
            z.kind,
            float(np.linalg.norm(found.offset)),
            unit,
            self._reacquire[z.kind].n,
            float(np.linalg.norm(found.drift_per_s)),
            unit,
            extra={"event": "reacquired", "kind": z.kind},
        )
        return True


def history_at(h: History, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(velocity, position) of the mechanisation's ring ``h`` at ``t_s``: :meth:`History.lookup`
    (:meth:`History.at`'s numbers to the bit, at a fraction of its cost): an aiding record from
    the queue is met with the state at its own time."""
    return h.lookup(t_s)


def _kind(record: AidingRecord) -> str:
    if isinstance(record, SpeedCourse):
        return "speed_course"
    if isinstance(record, Position):
        return "position"
    if isinstance(record, WaterSpeed):
        return "water_speed"
    raise TypeError(f"not an aiding record: {type(record).__name__}")
