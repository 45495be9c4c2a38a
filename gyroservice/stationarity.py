"""Stationarity monitor: decides from the signal itself whether the unit stands still.

The stream is cut into windows of ``window_s`` (by sample count at ``rate_hz``, not
by the wall clock). A window is *moving* when, against the reference (the mean of the
last ``REFERENCE_WINDOWS`` still windows of the current still period),

- its mean rate differs by more than the rate limit (a turn, a rocking base), or its rate
  spread exceeds the gyro spread floor by more than ``max_rate_dps`` (oscillation), or its
  mean rate exceeds the Earth rate by more than ``max_rate_dps`` (a steady turn, which has
  no spread);
- its mean specific force differs by more than ``max_vibration_mg`` (a knock, an
  acceleration; a tilt is a rotation, which the gyros' test sees first, and a change the
  gyros do not see is a bias step, gyroservice.faults).

The limit of the rate's mean test comes from evidence, not a fixed number (``noise_limits``,
the default): ``MEAN_LIMIT_SIGMA`` (6) standard deviations of the difference between a
window's mean and the reference, sigma the noise of one window's mean (:attr:`sigma_mean`): the
profile's ARW / VRW over the window plus its bias instability (its Allan floor), or,
without a profile, learned from the data (at least the scatter of consecutive quiet
windows' means, which sees noise that is not white), never above the ceilings below; plus
the data's quantum. ``max_rate_dps`` and ``max_vibration_mg`` cap them (with
``noise_limits`` off they are the limits, as before). A one-sample glitch (``GLITCH_SIGMA``)
is left out of a window's statistics (the aligners' robust means drop it too).

Integer-count data (delta angles and velocities in counts, remainder carried or not) have a
known LSB: it is inferred from the values' lattice (:func:`infer_quantum`) and added to the
floors: half an LSB to the per-sample spread (a count step is not vibration), LSB /
sqrt(12 n) to a window's mean.

A specific-force spread above the accelerometer floor by more than ``max_vibration_mg``
with the means stable (rate and specific force within their limits of the reference,
or of the previous window before there is one) is zero-mean vibration: it does not bias
the means the aligners use, so it is tolerated, counted and logged ("vibration 0.05 g
rms tolerated: means stable"). Vibration that rectifies into the mean is caught by the
mean test.

Noise floors (per-sample spread, RMS over the axes) come from the sensor profile (ARW,
VRW at ``rate_hz``). Without a profile they are learned from the data: the median
spread of the first ``LEARN_WINDOWS`` windows whose means are steady, then updated from
quiet stationary windows, falling fast and rising slowly (``FLOOR_RISE_GAIN``), and never
above a physical ceiling (``GYRO_ARW_CEILING_DPSH``, ``ACCEL_VRW_CEILING_UG_SQRT_HZ`` at
the sample rate): a unit that starts while vibrating cannot learn the vibration as its
noise beyond the noise of the worst sensor that can gyrocompass at all, and it re-learns
its true floor within a few quiet windows. Until the floors are learned the tests use the
ceilings.

Base motion: every window gets a verdict (:class:`~gyroservice.state.BaseMotion`). A
window that passes the tests above is STILL (no event). One that does not is told
SWAYING (a disturbed base: moored, rocking, idling, people aboard) or MOVING (a turn,
travel) over a trailing horizon of ``sway_horizon_s`` (longer than the longest sway
period: a 1 s window of a 10 s roll has a large rate, its horizon does not turn):

- the windows' mean rates are composed into attitudes (a rotation per window, Earth rate
  left in: 0.25 deg at most over 60 s); the heading of each window is its rotation about
  the horizon's mean down;
- *a turn*: a sustained heading change beyond the sway, judged over longer than the sway
  periods: the latest heading against the mean heading of the horizon's oldest quarter,
  beyond max(``max_heading_change_deg``, ``TURN_SWAY_FACTOR`` x the heading's rms scatter
  about its trend over the horizon but its latest quarter); where the sway sets that limit,
  confirmed by ``TURN_CONFIRM_WINDOWS`` windows moving away or one ``TURN_AT_ONCE_FACTOR``
  beyond; or, the horizon full, the latest quarter's mean heading beyond
  ``max_heading_change_deg`` from the oldest quarter's (a slow turn): MOVING. In the
  horizon's first quarter only beyond ``EARLY_TURN_FACTOR`` x ``max_heading_change_deg``;
  a hit not (yet) confirmed is MOVING, provisional;
- *tilt excursion*: the latest window's tilt from the horizon's mean above
  ``max_tilt_excursion_deg``: MOVING;
- *acceleration*: the windows' specific force turned into the horizon's reference frame by
  the composed attitudes, less its mean there, horizontal part, averaged over the last
  ``sway_accel_average_s``, above ``max_sway_accel_mg``: MOVING (a sustained push, the
  hull getting under way);
- otherwise the window is SWAYING once the horizon is full and either at least
  ``SWAY_MIN_MOTION_FRACTION`` of its windows were not still (motion that has lasted) or at
  least ``SWAY_MIN_EVENTS`` were, in more than one episode (repeated disturbances: a
  vehicle with its engine running, people walking on a platform). Before that (the first
  ``sway_horizon_s`` after a start, a single knock, the first seconds of a turn on a still
  base) it is MOVING, *provisional* (``MotionEvent.provisional``): the reason is the
  still-base test's, and the event says that swaying could not yet be told from moving.

Measured (tests/test_base_motion*.py, FOG noise, 100 Hz): a moored ship with roll 5 deg /
10 s, pitch 3 deg / 7 s and yaw +-1 or +-2 deg / 12 s, periodic or narrow-band random, is
never a turn in 300 s; a 90 deg turn at 3 deg/s from it is MOVING 3-4 s (+-1 deg yaw) or
5-7 s (+-2 deg) into it, at 1 deg/s 5-9 s; a steady turn slower than about
``max_heading_change_deg`` / (0.875 ``sway_horizon_s``) (0.06 deg/s) never is. An IMU alone
cannot tell a straight leg at constant speed from a moored hull: both are SWAYING (the
navigator, with aiding, knows it is under way). Each motion event carries its verdict and
reason.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .constants import OMEGA_IE_RAD_S
from .earth import G0_MPS2
from .quat import cross, exp_so3
from .samples import ImuBlock
from .state import BaseMotion

if TYPE_CHECKING:
    from .sensor_profile import SensorProfile

log = logging.getLogger(__name__)

#: Windows whose median spread becomes the learned noise floor (no sensor profile).
LEARN_WINDOWS = 5
#: Gains of the learned floor's update from quiet stationary windows: down fast, up slowly.
FLOOR_FALL_GAIN = 0.3
FLOOR_RISE_GAIN = 0.02
#: Physical ceilings of a learned floor, as noise densities (white up to Nyquist: the
#: per-sample spread is density x sqrt(rate)). A gyro with ARW above 0.1 deg/sqrt(h) gives a
#: heading sigma of degrees after minutes, so it cannot gyrocompass; 1 mg/sqrt(Hz) is several
#: times any navigation or tactical accelerometer (KVH 1750: 0.12 mg/sqrt(Hz)).
GYRO_ARW_CEILING_DPSH = 0.1
ACCEL_VRW_CEILING_UG_SQRT_HZ = 1000.0
#: A non-still window is SWAYING (a disturbed base) only when the full horizon holds at least
#: this many windows that were not still, in at least two episodes (not all in the current run). Derivation:
#: one knock or impulse is at most two
#: windows (it can straddle a boundary; the window after a motion event starts a new still
#: period and has no reference to differ from), so three are at least two separate
#: disturbances within the horizon: a disturbed base (a vehicle with its engine running,
#: people on a platform, a rocking hull), not an isolated knock.
SWAY_MIN_EVENTS = 3
#: ... or, in one episode, when at least this fraction of the horizon's windows were not still
#: (motion that has lasted: a rocking hull). One episode shorter than that (the first seconds
#: of a turn on a still base, a knock) stays MOVING, provisional: the heading test decides.
SWAY_MIN_MOTION_FRACTION = 0.5
#: A turn (fast test) is a heading change beyond max_heading_change_deg and beyond this many
#: times the heading's rms scatter over the horizon but its latest quarter (the yaw sway). Derivation: a
#: narrow-band random sway of rms A has a Rayleigh envelope, above 4 A in 0.03 % of the time
#: (exp(-8)); the oldest quarter's mean heading, the reference, is off by up to ~A: 5 A. A
#: periodic +-1 deg yaw (A = 0.71 deg) gives 3.5 deg; a turn at 3 deg/s crosses it in ~1 s.
TURN_SWAY_FACTOR = 5.0
#: The headings are kept about an anchor down within this of the horizon's mean down (a roll of
#: 5 deg about an axis 1 deg off moves the heading by ~0.09 deg)
HEADING_ANCHOR_DEG = 1.0
#: Consecutive windows beyond a sway-set turn limit (the heading moving away) that confirm a
#: turn: 3 s at 1 s windows, a quarter of a 12 s yaw period (a sway's excursion turns back
#: within a quarter period; a turn does not).
TURN_CONFIRM_WINDOWS = 3
#: ... or one window this far beyond it (7.5 A: a Rayleigh envelope is above 6.5 A, the
#: reference's error taken off, with probability exp(-21))
TURN_AT_ONCE_FACTOR = 1.5
#: In the horizon's first quarter (less than a sway period seen), a turn is definite only
#: beyond this many times max_heading_change_deg (9 deg: twice the largest excursion a
#: +-2 deg random yaw sway shows, ~4.4 deg); below, MOVING provisional
EARLY_TURN_FACTOR = 3.0
#: Evidence limits of the mean tests, in standard deviations of the window means' noise
#: (per axis). The test statistic |mean - reference|^2 / (sigma^2 (1 + 1/m)) is chi-square
#: with 3 degrees of freedom on a still base; 6 sigma (36) is exceeded with probability
#: 2e-7 per window on Gaussian noise, i.e. once in ~2 months of 1 s windows, and leaves a
#: factor ~1.5 for noise that is not Gaussian or for a floor learned from a few windows.
MEAN_LIMIT_SIGMA = 6.0
#: The reference of the mean tests: the mean of the last this many still windows of the
#: current still period (a step is caught at once; a slow bias drift is not a motion).
REFERENCE_WINDOWS = 10
#: A window's one sample this many standard deviations of the others (and of the spread
#: floor) from their mean is a glitch, left out of the window's statistics: 10 sigma is never
#: reached by Gaussian noise (1e-23) and is below a 1 deg/s spike on any gyro that can
#: gyrocompass.
GLITCH_SIGMA = 10.0
#: Quantum (LSB) inference: samples looked at, and how close to the lattice every value must be
#: (fraction of the LSB). Float data without a lattice fail the test and have no quantum.
QUANTUM_PROBE_SAMPLES = 4000
QUANTUM_TOLERANCE = 1e-3


def infer_quantum(x: np.ndarray) -> float:
    """The LSB of integer-count data (same unit as ``x``), 0.0 if ``x`` is not on a lattice.

    The candidate is the smallest difference between distinct values (pooled over the
    columns); it is the LSB when every value is an integer multiple of it to within
    ``QUANTUM_TOLERANCE`` of a count and the lattice is coarse (at least 1e-9 of the largest
    magnitude: a float's own resolution is not a quantum)."""
    # sorted, not np.unique: the same differences and extremes, without unique's import of
    # numpy.ma (20-40 ms of every replay's start-up)
    v = np.sort(np.asarray(x, dtype=float).ravel())
    v = v[np.isfinite(v)]
    d = np.diff(v)
    steps = d[d > 0]
    if len(steps) < 2:  # fewer than 3 distinct values
        return 0.0
    q = float(steps.min())
    big = float(np.max(np.abs(v)))
    if not q > 1e-9 * max(big, 1e-300):
        return 0.0
    r = v / q
    if float(np.max(np.abs(r - np.round(r)))) > QUANTUM_TOLERANCE:
        return 0.0
    return q


def swaying_refusal(method: str) -> str:
    """Why a still-only method shows MOTION (daemon) or is refused (``align``) on a swaying
    (disturbed) base."""
    return (
        f"swaying base: method {method} needs a still base (methods auto and sway work on a swaying base): "
        "the base moves without a turn or travel (rocking, people aboard, an engine running), and a still "
        "method's window means carry its net attitude change (degrees of heading)"
    )


@dataclass(frozen=True)
class MotionEvent:
    """A window that is not still: its start (s), the reason, the verdict, and whether the
    verdict is provisional (MOVING only because the horizon cannot yet tell swaying)."""

    t_s: float
    reason: str
    verdict: BaseMotion = BaseMotion.MOVING
    provisional: bool = False


def _glitch_candidates(
    x: np.ndarray, mean: np.ndarray, var: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """The glitch test's statistics of windows ``x`` (axis, window, sample) with per-axis
    ``mean`` and ``var`` (axis, window), all windows at once: per axis and window the mean and
    variance of the samples without the one farthest from the mean, and that sample's
    distance from them (``(mean_o, var_o, dev)``); and per window whether that distance exceeds
    ``GLITCH_SIGMA`` standard deviations of the others on some axis (the floor-independent
    half of :meth:`StationarityMonitor._glitch_free`'s test)."""
    n = x.shape[2]
    hi, lo = x.max(axis=2), x.min(axis=2)
    xm = np.where(hi - mean >= mean - lo, hi, lo)  # the sample farthest from the mean
    mean_o = (n * mean - xm) / (n - 1)
    var_o = np.maximum((n * (var + mean * mean) - xm * xm) / (n - 1) - mean_o * mean_o, 0.0)
    dev = np.abs(xm - mean_o)
    return (mean_o, var_o, dev), (dev > GLITCH_SIGMA * np.sqrt(var_o)).any(axis=0)


class StationarityMonitor:
    """The base-motion classifier (module docstring). ``update`` returns the events of
    the windows that are not still."""

    def __init__(
        self,
        rate_hz: float,
        profile: SensorProfile | None = None,
        max_rate_dps: float = 0.1,
        max_vibration_mg: float = 1.0,
        window_s: float = 1.0,
        *,
        sway_horizon_s: float = 60.0,
        max_heading_change_deg: float = 3.0,
        max_tilt_excursion_deg: float = 15.0,
        max_sway_accel_mg: float = 5.0,
        sway_accel_average_s: float = 30.0,
        noise_limits: bool = True,
    ) -> None:
        self.noise_limits = bool(noise_limits)
        self.quantum_g_rad_s: float | None = None  # None: not yet inferred; 0.0: no lattice
        self.quantum_a_mps2: float | None = None
        self._sigma_mean_learned: tuple[float, float] | None = None  # (gyro rad/s, accel m/s^2)
        self.window_n = max(2, int(round(window_s * rate_hz)))
        self.window_dt_s = self.window_n / float(rate_hz)
        self.horizon_n = max(2, int(round(sway_horizon_s / self.window_dt_s)))
        self.accel_n = min(self.horizon_n, max(1, int(round(sway_accel_average_s / self.window_dt_s))))
        self.max_heading_change_rad = np.radians(max_heading_change_deg)
        self.max_tilt_excursion_rad = np.radians(max_tilt_excursion_deg)
        self.max_sway_accel_mps2 = max_sway_accel_mg * 1e-3 * G0_MPS2
        self.max_rate_rad_s = np.radians(max_rate_dps)
        self.max_vib_mps2 = max_vibration_mg * 1e-3 * G0_MPS2
        self.ceiling_g_rad_s = np.radians(GYRO_ARW_CEILING_DPSH) / 60.0 * np.sqrt(rate_hz)
        self.ceiling_a_mps2 = ACCEL_VRW_CEILING_UG_SQRT_HZ * 1e-6 * G0_MPS2 * np.sqrt(rate_hz)
        if profile is not None:
            self.noise_g_rad_s = float(profile.gyro_arw_rad_sqrt_s) * np.sqrt(rate_hz)
            self.noise_a_mps2 = float(profile.accel_vrw_mps_sqrt_s) * np.sqrt(rate_hz)
            self.floor_source = "profile"
            # the bias instability (an Allan floor) adds its own window-to-window change
            self._instability = (
                float(getattr(profile, "gyro_bias_instability_rad_s", 0.0) or 0.0),
                float(getattr(profile, "accel_bias_instability_mps2", 0.0) or 0.0),
            )
        else:
            self.noise_g_rad_s, self.noise_a_mps2 = self.ceiling_g_rad_s, self.ceiling_a_mps2
            self.floor_source = "learning"
            self._instability = (0.0, 0.0)
        self._learn_g: list[float] = []
        self._learn_a: list[float] = []
        self._diffs_g: list[
            np.ndarray
        ] = []  # |change of the mean| between consecutive quiet windows, per axis
        self._diffs_a: list[np.ndarray] = []
        self._quiet_prev: tuple[np.ndarray, np.ndarray] | None = None
        self._all_diffs: list[np.ndarray] = []  # |change of the means| between consecutive windows, (6,)
        self._sigma_mean_data: tuple[float, float] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new alignment, a re-opened device). A learned noise floor
        belongs to the sensor and is kept."""
        self._buf_g: list[np.ndarray] = []
        self._buf_a: list[np.ndarray] = []
        self._buf_t: list[np.ndarray] = []
        self._buf_n = 0
        self._ref_n = 0
        self._ref_g = np.zeros(3)
        self._ref_a = np.zeros(3)
        self._ref_ring_g: list[np.ndarray] = []  # the last REFERENCE_WINDOWS still windows' means
        self._ref_ring_a: list[np.ndarray] = []
        self._att = np.eye(3)  # body attitude of the latest window's end in the first window's body frame
        self._h_att = np.zeros((self.horizon_n, 3, 3))  # per window: attitude at its centre
        self._h_fref = np.zeros((self.horizon_n, 3))  # per window: its specific force in the reference frame
        self._h_psi = np.zeros(self.horizon_n)  # per window: heading about the anchor's down (rad, unwrapped)
        self._anchor: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (down, e, n), reference frame
        self._psi_last = 0.0
        self._prev: tuple[np.ndarray, np.ndarray] | None = None  # means of the last window
        self.stationary_since_s: float | None = None
        self.last_event: MotionEvent | None = None
        self.windows = 0
        self.motion_events = 0
        self.vibration_windows = 0  # windows with tolerated zero-mean vibration
        self.glitch_samples = 0  # one-sample spikes left out of the windows' statistics
        self.last_vibration_note: str | None = None
        self._vibrating = False
        # the sway horizon: per window the rotation vector at its centre (rad, body, summed
        # from the reset), its mean specific force (m/s^2, body) and whether it was still;
        # a ring of horizon_n windows
        self._theta_rad = np.zeros(3)
        self._h_theta = np.zeros((self.horizon_n, 3))
        self._h_f = np.zeros((self.horizon_n, 3))
        self._h_still = np.zeros(self.horizon_n, dtype=bool)
        self._h_next = 0
        self._h_count = 0
        self.swaying_windows = 0
        self.last_verdict = BaseMotion.STILL
        self._turn_hits = 0  # consecutive windows beyond the heading limit
        self._turn_prev = 0.0

    @property
    def is_stationary(self) -> bool:
        return self.stationary_since_s is not None

    @property
    def noise_floor(self) -> dict[str, str | float]:
        """The per-sample noise floors in use and where they come from (profile, learning, learned),
        the data's quantum (LSB per sample, 0 without a lattice) and the noise of a window's means
        (1 sigma per axis) that sets the evidence limits of the mean tests."""
        sg, sa = self.sigma_mean
        return {
            "source": self.floor_source,
            "gyro_dps": float(np.degrees(self.noise_g_rad_s)),
            "accel_mg": float(self.noise_a_mps2 / G0_MPS2 * 1e3),
            "gyro_quantum_dps": float(np.degrees(self.quantum_g_rad_s or 0.0)),
            "accel_quantum_mg": float((self.quantum_a_mps2 or 0.0) / G0_MPS2 * 1e3),
            "gyro_mean_sigma_dph": float(np.degrees(sg) * 3600.0),
            "accel_mean_sigma_ug": float(sa / G0_MPS2 * 1e6),
        }

    @property
    def spread_floor(self) -> tuple[float, float]:
        """Per-sample spread a still unit shows (gyro rad/s, accel m/s^2): the noise floor and
        the quantum's rounding (at most half an LSB per sample, remainder carried or not)."""
        qg, qa = (self.quantum_g_rad_s or 0.0), (self.quantum_a_mps2 or 0.0)
        return float(np.hypot(self.noise_g_rad_s, 0.5 * qg)), float(np.hypot(self.noise_a_mps2, 0.5 * qa))

    @property
    def sigma_mean(self) -> tuple[float, float]:
        """1-sigma noise of one window's mean, per axis (gyro rad/s, accel m/s^2).

        White noise: the per-sample floor / sqrt(samples). Learned (no profile), at least the
        scatter of the change between consecutive quiet windows' means (robust: median of
        |change| / 0.6745 / sqrt 2), which sees noise that is not white (a unit's low-pass
        filter, bias instability at the window's time scale), and never above the ceilings'
        density / sqrt(window). With or without a profile, never below the robust scatter of the change
        between consecutive windows' means over the last horizon (all windows: the median ignores
        a minority of motion), capped at the same ceilings: a profile that claims less noise
        than the data show does not make every window motion, and a rocking base, whose scatter
        is above the ceilings, still is. Quantisation adds at most LSB / sqrt(12 n) (the rounding of
        each sample independent: without carry; with the remainder carried it is LSB / n). A
        profile's bias instability (its Allan floor) is added: it is the scatter of window means
        the drift alone makes at the window's time scale."""
        n = self.window_n
        sg, sa = self.noise_g_rad_s / np.sqrt(n), self.noise_a_mps2 / np.sqrt(n)
        if self.floor_source == "learned" and self._sigma_mean_learned is not None:
            lg, la = self._sigma_mean_learned
            sg, sa = max(sg, lg), max(sa, la)
        if self._sigma_mean_data is not None:  # never below what the data show (a profile that claims less)
            sg, sa = max(sg, self._sigma_mean_data[0]), max(sa, self._sigma_mean_data[1])
        sg = min(sg, self.ceiling_g_rad_s / np.sqrt(n))
        sa = min(sa, self.ceiling_a_mps2 / np.sqrt(n))
        sg, sa = float(np.hypot(sg, self._instability[0])), float(np.hypot(sa, self._instability[1]))
        qg, qa = (self.quantum_g_rad_s or 0.0), (self.quantum_a_mps2 or 0.0)
        return float(np.hypot(sg, qg / np.sqrt(12.0 * n))), float(np.hypot(sa, qa / np.sqrt(12.0 * n)))

    def mean_limits(self, m: int) -> tuple[float, float]:
        """Limits of the mean tests against a reference of ``m`` windows (gyro rad/s, accel
        m/s^2): the rate's at ``MEAN_LIMIT_SIGMA`` sigma of the difference (module docstring),
        never above the configured ``max_rate_dps``; the specific force's ``max_vibration_mg``
        (a tilt is seen by the gyros); both fixed with ``noise_limits`` off."""
        if not self.noise_limits:
            return self.max_rate_rad_s, self.max_vib_mps2
        sg, _ = self.sigma_mean
        k = MEAN_LIMIT_SIGMA * np.sqrt(1.0 + 1.0 / max(m, 1))
        # the specific force keeps its fixed limit: a tilt is a rotation, which the gyros'
        # evidence test sees first (0.1 deg in a second is 0.1 deg/s, ~1000x a FOG's limit);
        # a change the gyros do not see is a bias step (gyroservice.faults tells it) or a
        # push (the horizon's acceleration test)
        return min(self.max_rate_rad_s, k * sg), self.max_vib_mps2

    def update(self, block: ImuBlock) -> list[MotionEvent]:
        """Feed samples; returns the motion events of the windows completed."""
        events: list[MotionEvent] = []
        if len(block) == 0:
            return events
        self._buf_g.append(block.gyro_rad_s)
        self._buf_a.append(block.accel_mps2)
        self._buf_t.append(block.t_s)
        self._buf_n += len(block)
        if self._buf_n < self.window_n:
            return events
        g = np.concatenate(self._buf_g)
        a = np.concatenate(self._buf_a)
        t = np.concatenate(self._buf_t)
        if self.quantum_g_rad_s is None:  # the data's LSB, from its value lattice (once)
            self.quantum_g_rad_s = infer_quantum(g[:QUANTUM_PROBE_SAMPLES])
            self.quantum_a_mps2 = infer_quantum(a[:QUANTUM_PROBE_SAMPLES])
            if self.quantum_g_rad_s or self.quantum_a_mps2:
                fl = self.noise_floor
                log.info(
                    "integer-count data: gyro LSB %.3g deg/s, accel LSB %.3g mg per sample (from the "
                    "values' lattice)",
                    fl["gyro_quantum_dps"],
                    fl["accel_quantum_mg"],
                    extra={"event": "quantum", **fl},
                )
        wn = self.window_n
        nw = len(t) // wn
        n_full = nw * wn
        # statistics of all complete windows at once (axis-major copies: contiguous
        # reductions are ~3x faster than over the strided (window, sample, axis) view);
        # only the verdicts are sequential
        gw = np.ascontiguousarray(g[:n_full].T).reshape(3, nw, wn)
        aw = np.ascontiguousarray(a[:n_full].T).reshape(3, nw, wn)
        mg, ma = gw.mean(axis=2).T, aw.mean(axis=2).T
        vg, va = gw.var(axis=2), aw.var(axis=2)
        sg = np.sqrt(vg.mean(axis=0))
        sa = np.sqrt(va.mean(axis=0))
        # the glitch test's candidates, batched (per window it cost more than the verdict): a
        # window whose farthest sample is within GLITCH_SIGMA of the others' spread on every
        # axis has no glitch whatever the floor, and keeps its statistics as they are
        others_g, cand_g = _glitch_candidates(gw, mg.T, vg)
        others_a, cand_a = _glitch_candidates(aw, ma.T, va)
        t0 = t[:n_full:wn]
        for k in range(nw):
            mgk, mak, sgk, sak = mg[k], ma[k], float(sg[k]), float(sa[k])
            if self.last_verdict is BaseMotion.STILL and wn >= 4:
                # a glitch matters to a still period only (it could end it): looked for there
                floor_g, floor_a = self.spread_floor
                if cand_g[k]:
                    mgk, sgk = self._glitch_free([o[:, k] for o in others_g], mgk, vg[:, k], floor_g)
                if cand_a[k]:
                    mak, sak = self._glitch_free([o[:, k] for o in others_a], mak, va[:, k], floor_a)
            ev = self._window(float(t0[k]), mgk, mak, sgk, sak)
            if ev is not None:
                events.append(ev)
        self._buf_g, self._buf_a, self._buf_t = [g[n_full:]], [a[n_full:]], [t[n_full:]]
        self._buf_n = len(t) - n_full
        return events

    def _glitch_free(
        self, others: list[np.ndarray], mean: np.ndarray, var: np.ndarray, floor: float
    ) -> tuple[np.ndarray, float]:
        """One window's per-axis mean and its spread (RMS over the axes) without a one-sample
        glitch (``others``: the window's ``(mean_o, var_o, dev)`` of :func:`_glitch_candidates`;
        ``mean``, ``var`` its per-axis statistics): the sample farthest from the mean is left
        out when it lies more than ``GLITCH_SIGMA`` standard deviations of the others, and of
        the spread floor, from their mean (a spike the aligners' robust means drop too; a knock
        spans several samples and stays, vibration's peaks are ~1.4 rms). Counted in
        ``glitch_samples``."""
        mean_o, var_o, dev = others
        glitch = (dev > GLITCH_SIGMA * np.sqrt(var_o)) & (dev > GLITCH_SIGMA * floor)
        if glitch.any():
            self.glitch_samples += int(glitch.sum())
            mean, var = np.where(glitch, mean_o, mean), np.where(glitch, var_o, var)
        return mean, float(np.sqrt(var.mean()))

    def _mean_change(
        self, mg: np.ndarray, ma: np.ndarray, ref_g: np.ndarray, ref_a: np.ndarray, m: int = 1, what: str = ""
    ) -> str | None:
        """Reason if the window's means moved from (ref_g, ref_a), a reference of ``m`` windows,
        beyond the limits (:meth:`mean_limits`), else None."""
        lim_g, lim_a = self.mean_limits(m)
        dg = float(np.linalg.norm(mg - ref_g))
        da = float(np.linalg.norm(ma - ref_a))
        if dg > lim_g:
            return (
                f"rotation: mean rate changed{what} by {np.degrees(dg):.4f} deg/s (limit "
                f"{np.degrees(lim_g):.4f})"
            )
        if da > lim_a:
            return (
                f"motion: specific force changed{what} by {da / G0_MPS2 * 1e3:.3f} mg (limit "
                f"{lim_a / G0_MPS2 * 1e3:.3f})"
            )
        return None

    def _window(
        self, t0_s: float, mg: np.ndarray, ma: np.ndarray, sg: float, sa: float
    ) -> MotionEvent | None:
        """Verdict on one window from its mean rate and specific force and their spreads
        (RMS over the axes of the per-axis standard deviations)."""
        self.windows += 1
        prev, self._prev = self._prev, (mg, ma)
        if prev is not None:
            self._all_diffs.append(np.abs(np.concatenate([mg - prev[0], ma - prev[1]])))
            if len(self._all_diffs) > self.horizon_n:
                del self._all_diffs[0]
            if len(self._all_diffs) >= LEARN_WINDOWS - 1 and (
                self.windows % 10 == 0 or len(self._all_diffs) < 10
            ):
                med = np.median(np.asarray(self._all_diffs), axis=0) / (0.6745 * np.sqrt(2.0))
                self._sigma_mean_data = (float(np.median(med[:3])), float(np.median(med[3:])))
        half = mg * (0.5 * self.window_dt_s)
        k = self._h_next
        self._h_theta[k] = self._theta_rad + half
        self._theta_rad = self._theta_rad + 2.0 * half
        # the attitude composed window by window (a rotation, not a sum of small angles: a
        # 5 deg roll with a 3 deg pitch must not leak into the heading)
        rot_half = exp_so3(half)
        self._h_att[k] = self._att @ rot_half
        self._h_fref[k] = self._h_att[k] @ ma
        if self._anchor is None:
            self._anchor = _heading_axes(self._h_fref[k])
        _, e, nv = self._anchor
        x = self._h_att[k] @ e
        p = float(np.arctan2(x @ nv, x @ e))
        self._psi_last += (p - self._psi_last + np.pi) % (2.0 * np.pi) - np.pi
        self._h_psi[k] = self._psi_last
        self._att = self._h_att[k] @ rot_half
        self._h_f[k] = ma
        self._h_next = (k + 1) % self.horizon_n
        self._h_count = min(self._h_count + 1, self.horizon_n)
        reason = None
        vibrating = False
        floor_g, floor_a = self.spread_floor
        if sg > floor_g + self.max_rate_rad_s:
            reason = (
                f"rotation: rate spread {np.degrees(sg):.3f} deg/s above noise exceeds "
                f"{np.degrees(self.max_rate_rad_s):.3f} deg/s"
            )
        elif self._ref_n:
            reason = self._mean_change(mg, ma, self._ref_g, self._ref_a, self._ref_n)
        if reason is None and (steady := float(np.linalg.norm(mg))) > OMEGA_IE_RAD_S + self.max_rate_rad_s:
            # a steady turn (no spread, and no reference since its start) is not still either
            reason = (
                f"rotation: steady rate {np.degrees(steady):.3f} deg/s exceeds the Earth rate by more than "
                f"{np.degrees(self.max_rate_rad_s):.3f} deg/s"
            )
        if reason is None and sa > floor_a + self.max_vib_mps2:
            # steady means: against the reference, or before there is one against the previous window
            steady = self._ref_n > 0 or (prev is not None and self._mean_change(mg, ma, *prev) is None)
            if steady:
                vibrating = True
            else:
                reason = (
                    f"vibration: {(sa - floor_a) / G0_MPS2 * 1e3:.2f} mg above the noise floor exceeds "
                    f"{self.max_vib_mps2 / G0_MPS2 * 1e3:.2f} mg, means not yet known to be steady"
                )
        self._h_still[k] = reason is None
        if reason is not None:
            self._ref_n = 0
            self._ref_ring_g, self._ref_ring_a = [], []
            self._quiet_prev = None
            self.stationary_since_s = None
            self.motion_events += 1
            self._vibrating = False
            self.last_event = self._base_motion(t0_s, reason)
            self.last_verdict = self.last_event.verdict
            self.swaying_windows += self.last_verdict is BaseMotion.SWAYING
            return self.last_event
        self.last_verdict = BaseMotion.STILL
        self._turn_hits = 0
        if vibrating:
            self._quiet_prev = None
            self._note_vibration(t0_s, sa)
        else:
            self._vibrating = False
            if self.floor_source != "profile":
                self._learn_floor(sg, sa, mg, ma)
        # stationary window: the reference is the mean of the last REFERENCE_WINDOWS of them
        self._ref_ring_g.append(mg)
        self._ref_ring_a.append(ma)
        if len(self._ref_ring_g) > REFERENCE_WINDOWS:
            del self._ref_ring_g[0], self._ref_ring_a[0]
        self._ref_n = len(self._ref_ring_g)
        self._ref_g = np.mean(self._ref_ring_g, axis=0)
        self._ref_a = np.mean(self._ref_ring_a, axis=0)
        if self.stationary_since_s is None:
            self.stationary_since_s = t0_s
        return None

    def _horizon(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The horizon's windows, oldest first: rotation vectors, attitudes, mean specific
        forces (body) and the same in the reference frame, and their ring positions."""
        n, k = self._h_count, self._h_next
        order = np.arange(k - n, k) % self.horizon_n
        return self._h_theta[order], self._h_att[order], self._h_f[order], self._h_fref[order], order

    def _headings(self, att: np.ndarray, f_ref: np.ndarray, order: np.ndarray) -> np.ndarray:
        """Heading (rad, unwrapped) of each horizon window about the anchor's down, kept per
        window as it comes; the anchor follows the horizon's mean down (re-anchored, and the
        horizon's headings recomputed, when they are ``HEADING_ANCHOR_DEG`` apart: the Earth's
        rotation turns the reference frame 15 deg/h)."""
        m = f_ref.sum(axis=0)
        down = -m / max(float(np.sqrt(m @ m)), 1e-9)
        if self._anchor is None or float(down @ self._anchor[0]) < np.cos(np.radians(HEADING_ANCHOR_DEG)):
            self._anchor = _heading_axes(-down)
            _, e, nv = self._anchor
            x = att @ e  # the reference axis carried by each window's rotation
            psi = np.unwrap(np.arctan2(x @ nv, x @ e))
            self._h_psi[order] = psi
            self._psi_last = float(psi[-1])
            return psi
        return self._h_psi[order]

    def _base_motion(self, t0_s: float, reason: str) -> MotionEvent:
        """SWAYING or MOVING for a window that is not still (module docstring)."""
        theta, att, f, f_ref, order = self._horizon()
        f0 = f.mean(axis=0)
        down = -f0 / max(float(np.linalg.norm(f0)), 1e-9)
        # a turn: a sustained heading change beyond the sway. The latest heading against the
        # mean heading of the oldest quarter of the horizon (15 s of the default 60 s: at least
        # one period of a 5-15 s yaw sway, which averages to ~0 there), so a zero-mean yaw
        # sway of amplitude A shows at most ~1.3 A, while a turn at rate r shows r t at once
        # after a still or swaying start, and a steady turn r x 0.9 horizon
        psi = self._headings(att, f_ref, order)
        q = max(1, len(psi) // 4)
        old = float(psi[:q].mean())
        turn = float(abs(psi[-1] - old))  # the latest heading
        held = float(abs(psi[-q:].mean() - old))  # the recent quarter's mean: a sustained change
        # the fast test's limit grows with the heading's own scatter (the yaw sway) about its
        # trend over the horizon but its latest quarter (where a turn that has just begun is). Where the sway
        # sets the limit, a random sway's growing envelope can cross it for a window or two:
        # then it takes TURN_CONFIRM_WINDOWS consecutive windows beyond it, the heading still
        # moving away, or TURN_AT_ONCE_FACTOR times the limit (a turn at 3 deg/s: 1-2 s more)
        ref = psi[: max(1, len(psi) - q)]
        if len(ref) >= 3:  # about its linear trend: a turn is a trend, a sway is not
            k = np.arange(len(ref), dtype=float)
            k -= k.mean()
            ref = ref - ref.mean()
            ref = ref - k * (float(k @ ref) / float(k @ k))
        sway_rms = float(np.sqrt(np.mean(ref * ref)))

        limit = max(self.max_heading_change_rad, TURN_SWAY_FACTOR * sway_rms)
        hit = turn > limit
        growing = hit and self._turn_hits > 0 and turn > self._turn_prev
        self._turn_hits = (self._turn_hits + 1) if growing or (hit and self._turn_hits == 0) else int(hit)
        self._turn_prev = turn
        # before the horizon is full the sway's scatter is known from less than the horizon:
        # only TURN_AT_ONCE_FACTOR times the limit confirms there; in its first quarter (less
        # than a sway period seen) only EARLY_TURN_FACTOR times max_heading_change_deg as well
        full, quarter = self._h_count >= self.horizon_n, self._h_count >= self.horizon_n / 4
        confirmed = hit and (
            limit <= self.max_heading_change_rad
            or turn > TURN_AT_ONCE_FACTOR * limit
            or (self._turn_hits >= TURN_CONFIRM_WINDOWS and full)
        )
        confirmed = confirmed and (quarter or turn > EARLY_TURN_FACTOR * self.max_heading_change_rad)
        # the sustained test compares quarters of a full horizon (each longer than a sway period)
        held = held if self._h_count >= self.horizon_n else 0.0
        if hit or held > self.max_heading_change_rad:
            seen_s = self._h_count * self.window_dt_s
            early = hit and not confirmed and held <= self.max_heading_change_rad
            what = (
                (
                    f"heading changed by {np.degrees(turn):.2f} deg within {seen_s:.0f} s (limit "
                    f"{np.degrees(limit):.2f}"
                    + (
                        f": 5 x the heading sway {np.degrees(sway_rms):.2f} deg rms"
                        if limit > self.max_heading_change_rad
                        else ""
                    )
                    + ")"
                )
                if turn > limit
                else (
                    f"mean heading of the last {q * self.window_dt_s:.0f} s {np.degrees(held):.2f} deg from "
                    "the first's "
                    f"(limit {np.degrees(self.max_heading_change_rad):.2f})"
                )
            )
            return MotionEvent(
                t0_s,
                f"{reason}; a turn: {what}"
                + (
                    (
                        f" (a turn cannot yet be told from a yaw sway: {seen_s:.0f} of "
                        f"{self.horizon_n * self.window_dt_s / 4:.0f} s seen)"
                        if self._h_count < self.horizon_n / 4
                        else f" (a turn or a yaw sway: {self._turn_hits} of {TURN_CONFIRM_WINDOWS} windows)"
                    )
                    if early
                    else ""
                ),
                provisional=early,
            )
        rel = theta - theta.mean(axis=0)
        tilt_vec = rel[-1] - (rel[-1] @ down) * down
        tilt = float(np.linalg.norm(tilt_vec))
        if tilt > self.max_tilt_excursion_rad:
            return MotionEvent(
                t0_s,
                f"{reason}; tilted {np.degrees(tilt):.2f} deg from the horizon's mean attitude "
                f"(limit {np.degrees(self.max_tilt_excursion_rad):.2f})",
            )
        # specific force less gravity as the gyros carry it: each window's mean specific force
        # turned into the horizon's reference body frame by the composed attitude (a 5-10 deg
        # roll: the small-angle f0 - theta x f0 leaves theta^2 / 2 g, 4 mg at 5 deg), less the
        # horizon's mean there, horizontal part
        m = self.accel_n
        f_ref0 = f_ref.mean(axis=0)
        down_ref = -f_ref0 / max(float(np.linalg.norm(f_ref0)), 1e-9)
        acc_vec = (f_ref[-m:] - f_ref0).mean(axis=0)
        acc = float(np.linalg.norm(acc_vec - (acc_vec @ down_ref) * down_ref))
        if acc > self.max_sway_accel_mps2:
            return MotionEvent(
                t0_s,
                f"{reason}; accelerating: {acc / G0_MPS2 * 1e3:.2f} mg horizontal over the last "
                f"{min(m, self._h_count) * self.window_dt_s:.0f} s (limit "
                f"{self.max_sway_accel_mps2 / G0_MPS2 * 1e3:.2f})",
            )
        seen_s = self._h_count * self.window_dt_s
        if self._h_count < self.horizon_n:
            return MotionEvent(
                t0_s,
                f"{reason} (swaying cannot yet be told from moving: {seen_s:.0f} of "
                f"{self.horizon_n * self.window_dt_s:.0f} s seen)",
                provisional=True,
            )
        disturbed = int(self.horizon_n - np.count_nonzero(self._h_still))
        # the trailing run of windows that are not still (the latest included)
        order = (np.arange(self._h_next - self.horizon_n, self._h_next) % self.horizon_n)[::-1]
        still_rev = self._h_still[order]
        run = int(np.argmax(still_rev)) if still_rev.any() else self.horizon_n
        sustained = disturbed >= SWAY_MIN_MOTION_FRACTION * self.horizon_n
        repeated = disturbed >= SWAY_MIN_EVENTS and disturbed > run
        if not (sustained or repeated):
            return MotionEvent(
                t0_s,
                f"{reason} ({disturbed} of {self.horizon_n} windows of the last {seen_s:.0f} s "
                f"not still: not yet a disturbed base, which needs {SWAY_MIN_EVENTS})",
                provisional=True,
            )
        return MotionEvent(
            t0_s,
            f"swaying (disturbed base, no turn or travel): {disturbed} of {self.horizon_n} windows "
            f"not still, heading within {np.degrees(turn):.2f} deg, tilt {np.degrees(tilt):.2f} deg "
            f"from the mean, {acc / G0_MPS2 * 1e3:.2f} mg horizontal over {seen_s:.0f} s ({reason})",
            BaseMotion.SWAYING,
        )

    def _note_vibration(self, t0_s: float, sa: float) -> None:
        self.vibration_windows += 1
        # vector RMS of what the floor does not explain (sa is the RMS over the axes)
        vib_g = float(np.sqrt(3.0 * max(sa**2 - self.noise_a_mps2**2, 0.0))) / G0_MPS2
        self.last_vibration_note = f"vibration {vib_g:.2g} g rms tolerated: means stable"
        if not self._vibrating:  # once per episode, not every window
            log.info(
                "%s",
                self.last_vibration_note,
                extra={"event": "vibration", "t_s": t0_s, "vibration_g_rms": vib_g},
            )
        self._vibrating = True

    def _learn_floor(self, sg: float, sa: float, mg: np.ndarray, ma: np.ndarray) -> None:
        """Learn (median of the first LEARN_WINDOWS quiet windows) or track the noise floor,
        capped at the physical ceilings; and the scatter of consecutive quiet windows' means
        (the last ``self.horizon_n`` changes, :attr:`sigma_mean`)."""
        if self._quiet_prev is not None:
            self._diffs_g.append(np.abs(mg - self._quiet_prev[0]))
            self._diffs_a.append(np.abs(ma - self._quiet_prev[1]))
            if len(self._diffs_g) > self.horizon_n:
                del self._diffs_g[0], self._diffs_a[0]
            if len(self._diffs_g) >= LEARN_WINDOWS - 1:
                c = 1.0 / (0.6745 * np.sqrt(2.0))
                self._sigma_mean_learned = (
                    float(np.median(self._diffs_g)) * c,
                    float(np.median(self._diffs_a)) * c,
                )
        self._quiet_prev = (mg, ma)
        if self.floor_source == "learning":
            self._learn_g.append(sg)
            self._learn_a.append(sa)
            if len(self._learn_g) < LEARN_WINDOWS:
                return
            self.noise_g_rad_s = min(float(np.median(self._learn_g)), self.ceiling_g_rad_s)
            self.noise_a_mps2 = min(float(np.median(self._learn_a)), self.ceiling_a_mps2)
            self._learn_g, self._learn_a = [], []
            self.floor_source = "learned"
            fl = self.noise_floor
            log.info(
                "stationarity noise floor learned from the data (no sensor profile): gyro %.4f deg/s, "
                "accel %.3f mg per sample over %d windows",
                fl["gyro_dps"],
                fl["accel_mg"],
                LEARN_WINDOWS,
                extra={"event": "noise_floor", **fl},
            )
            return
        for attr, s, cap in (
            ("noise_g_rad_s", sg, self.ceiling_g_rad_s),
            ("noise_a_mps2", sa, self.ceiling_a_mps2),
        ):
            cur = getattr(self, attr)
            gain = FLOOR_FALL_GAIN if s < cur else FLOOR_RISE_GAIN
            setattr(self, attr, min(cur + gain * (s - cur), cap))


def _heading_axes(f_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(down, e, n) for specific force ``f_ref``: down = -f/|f|, e the axis least aligned
    with it made horizontal, n = down x e: a heading is atan2(x . n, x . e)."""
    down = -f_ref / max(float(np.sqrt(f_ref @ f_ref)), 1e-9)
    e = np.zeros(3)
    e[int(np.argmin(np.abs(down)))] = 1.0
    e = e - (e @ down) * down
    e /= float(np.sqrt(e @ e))
    return down, e, cross(down, e)


class WindowCutter:
    """A stream cut into a monitor's windows, each with its event (None: still), for a
    caller that feeds windows on (``gyroservice align``, method ``auto`` offline)."""

    def __init__(self, monitor: StationarityMonitor) -> None:
        self.monitor = monitor
        self._buf: list[ImuBlock] = []

    def feed(self, block: ImuBlock) -> list[tuple[ImuBlock, MotionEvent | None]]:
        """The windows ``block`` completes, in order."""
        return [(run, ev) for run, _, ev in self._cut(block, runs=False)]

    def feed_runs(self, block: ImuBlock) -> list[tuple[ImuBlock, int, MotionEvent | None]]:
        """As :meth:`feed`, but consecutive still windows come as one run: (samples, number
        of windows, None); a window that is not still as (window, 1, its event)."""
        return self._cut(block, runs=True)

    def _cut(self, block: ImuBlock, runs: bool) -> list[tuple[ImuBlock, int, MotionEvent | None]]:
        if len(block) == 0:
            return []
        self._buf.append(block)
        w0 = self.monitor.windows
        events = {ev.t_s: ev for ev in self.monitor.update(block)}
        done = self.monitor.windows - w0
        if not done:
            return []
        allb = ImuBlock.concat(self._buf)
        wn = self.monitor.window_n
        starts = allb.t_s[0 : done * wn : wn].tolist()
        out: list[tuple[ImuBlock, int, MotionEvent | None]] = []
        k = 0
        while k < done:
            ev = events.get(starts[k])
            j = k + 1
            if runs and ev is None:
                while j < done and starts[j] not in events:
                    j += 1
            out.append((allb.select(slice(k * wn, j * wn)), j - k, ev))
            k = j
        rest = allb.select(slice(done * wn, None))
        self._buf = [rest] if len(rest) else []
        return out

    @property
    def tail(self) -> ImuBlock | None:
        """The samples after the last whole window (None if there are none)."""
        if not self._buf:
            return None
        return ImuBlock.concat(self._buf) if len(self._buf) > 1 else self._buf[0]
