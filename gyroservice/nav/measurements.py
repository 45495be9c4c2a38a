"""The navigation filter's measurements: each builds ``y = h(estimate) - z``, its
Jacobian ``H`` in the error state (:mod:`.filter`) and its noise ``R``; the navigator
gates each with a chi-square test of the innovation and counts it per kind.

Kinds (:data:`KINDS`):

- ``zupt``: zero velocity while the motion classifier says still (3 rows, NED).
- ``sway_displacement``: while swaying in place, the horizontal position stays at the
  anchor taken when the swaying began (2 rows; the anchor's own error is a cloned state,
  so the measurement is the displacement, not an absolute position). R: the hull's
  excursion on its mooring.
- ``height_hold``: the height stays at the reference (the site's), a ship's vertical
  channel (1 row). R: heave, tide, squat.
- ``speed_course``: SOG/COG as a horizontal NED velocity (2 rows). R: the SOG sigma
  along the track, SOG x COG sigma across it (never below the SOG sigma), so a slow
  ship's noisy COG weighs nothing.
- ``position``: a horizontal fix, north and east in metres (2 rows; the fix's height is
  not used: the height hold is the vertical reference).
- ``water_speed``: speed through water along the fore axis (1 row): the fore component
  of the velocity relative to the water, (C_bn (v - current))_x. The current is unknown:
  two filter states (north, east) with a prior sigma and a slow random walk. With the
  log alone it cannot be told from the velocity, so the log bounds the velocity error
  only to the current's sigma (honestly); with SOG/COG or fixes as well it is estimated.

Hostile numbers: every function here returns a measurement whatever its arguments, never
an exception. The aiding ones (``speed_course``, ``position``, ``water_speed``) check
everything: when a record's numbers are beyond what any decoder passes (a speed above
:data:`~gyroservice.aiding.records.MAX_SPEED_CEILING_KN`, an angle beyond two turns, a
latitude beyond a pole, NaN, Inf), the estimate is not finite or absurd, a sigma is outside
[1e-6, 1e7], or the arithmetic overflows, the innovation is NaN (:func:`refused`): the
navigator's gate rejects a non-finite chi-square and counts the record as received and
rejected. The pseudo-measurements the navigator makes of its own estimate every epoch
(``zupt``, ``sway_displacement``, ``height_hold``: no number from outside, and on the
replay's hot path) only check their sigma (a huge one would raise OverflowError in
``**``); a non-finite estimate gives a non-finite chi-square, which the gate rejects.

Re-acquisition (:class:`Reacquisition`): a gate protects the estimate from one bad aid,
but when the estimate itself is off by more than its sigma says (a long outage with an
unmodelled drift, a datum or antenna change) every later record of that kind is
rejected too, forever. After ``n`` consecutive rejected records of one kind whose
innovations agree with each other (an offset plus a linear drift, fitted; its residual
chi-square within the gate), the estimate, not the aid, is taken to be wrong: the
navigator inflates that part of the covariance and uses the record. One bad record, or a
burst of records that scatter, is still rejected.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..aiding.records import (
    MAX_SPEED_CEILING_KN,
    MPS_PER_KNOT,
    AidingRecord,
    Position,
    SpeedCourse,
    WaterSpeed,
)
from ..earth import radii_m_scalar
from .filter import ANCHOR, CURRENT, N_STATES, PHI, POS, VEL

KINDS = ("zupt", "sway_displacement", "height_hold", "speed_course", "position", "water_speed")


@dataclass(frozen=True)
class Measurement:
    kind: str
    y: np.ndarray
    H: np.ndarray
    R: np.ndarray


@dataclass
class Counter:
    """Measurements of one kind: received, used (passed the gate), rejected (gate or
    too old); ``last_chi2`` the last innovation statistic."""

    received: int = 0
    used: int = 0
    rejected: int = 0
    last_chi2: float = float("nan")
    #: used after re-acquisition (:class:`Reacquisition`; each also counted in ``used``)
    reacquired: int = 0

    def as_dict(self) -> dict[str, float]:
        return {
            "received": self.received,
            "used": self.used,
            "rejected": self.rejected,
            "last_chi2": self.last_chi2,
            "reacquired": self.reacquired,
        }


@dataclass
class Counters:
    by_kind: dict[str, Counter] = field(default_factory=lambda: {k: Counter() for k in KINDS})

    def __getitem__(self, kind: str) -> Counter:
        return self.by_kind[kind]

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {k: c.as_dict() for k, c in self.by_kind.items()}


@lru_cache(maxsize=64)
def chi2_threshold(probability: float, dof: int) -> float:
    """The chi-square value a correct innovation of ``dof`` rows stays below with ``probability``
    (:func:`.filter.chi2_quantile`: importing scipy.special alone costs ~0.2 s of every start)."""
    from .filter import chi2_quantile

    return chi2_quantile(probability, dof)


_SPEED_CEILING_MPS = MAX_SPEED_CEILING_KN * MPS_PER_KNOT
# bounds on what the functions take, far outside any config and any sane estimate, which
# keep y^T S^-1 y finite: a sigma (m, m/s) in [1e-6, 1e7] (the config's smallest is 1e-4),
# an estimated speed under 1e6 m/s, a height or a displacement under 1e9 m
_SIGMA_MIN, _SIGMA_MAX = 1e-6, 1e7
_SPEED_EST_MAX_MPS = 1e6
_LENGTH_EST_MAX_M = 1e9
_ANGLE_MAX_RAD = 4.0 * math.pi


def _rows(n: int) -> np.ndarray:
    return np.zeros((n, N_STATES))


def _fixed_rows(block: slice) -> np.ndarray:
    """The Jacobian of a horizontal measurement of ``block``'s first two states (read-only,
    shared: the aids' H, built once instead of per record)."""
    H = _rows(2)
    H[:, block.start : block.start + 2] = np.eye(2)
    H.flags.writeable = False
    return H


_H_SPEED_COURSE = _fixed_rows(VEL)
_H_POSITION = _fixed_rows(POS)


def _fl(a: np.ndarray) -> list[float]:
    """An estimate's entries as Python floats (flattened)."""
    x = a if isinstance(a, np.ndarray) and a.dtype == np.float64 else np.asarray(a, dtype=float)
    return x.ravel().tolist()


def refused(kind: str, H: np.ndarray) -> Measurement:
    """A measurement no gate passes: a NaN innovation (its chi-square is NaN) with a unit R,
    so the filter's solve stays well posed."""
    n = H.shape[0]
    return Measurement(kind, np.full(n, np.nan), H, np.eye(n))


def _variance(sigma: float) -> float | None:
    """sigma^2 for a sigma within [1e-6, 1e7], else None (float ``**`` would raise
    OverflowError on a huge one)."""
    return float(sigma) * float(sigma) if _SIGMA_MIN <= sigma <= _SIGMA_MAX else None


def _bad_record(record: AidingRecord) -> bool:
    """Numbers no arithmetic here should see: a speed beyond the ceiling (either sign:
    a noisy log reads slightly negative at rest), an angle beyond two turns, a latitude
    beyond a pole, a height beyond 1e9 m. Looser than the decoders' bounds
    (:func:`~gyroservice.aiding.records.out_of_range`: a course in [0, 2 pi), speeds >= 0):
    a caller's course in (-pi, pi] is fine here."""
    if isinstance(record, SpeedCourse):
        return not (abs(record.sog_mps) <= _SPEED_CEILING_MPS and abs(record.cog_rad) <= _ANGLE_MAX_RAD)
    if isinstance(record, WaterSpeed):
        return not abs(record.stw_mps) <= _SPEED_CEILING_MPS
    h = record.height_m  # not used here, but a record carrying an absurd one is not trusted
    return not (
        abs(record.latitude_rad) <= 0.5 * math.pi
        and abs(record.longitude_rad) <= _ANGLE_MAX_RAD
        and (h is None or abs(h) < _LENGTH_EST_MAX_M)
    )


def zupt(v_ned_mps: np.ndarray, sigma_mps: float) -> Measurement:
    H = _rows(3)
    H[:, VEL] = np.eye(3)
    var = _variance(sigma_mps)
    if var is None:
        return refused("zupt", H)
    return Measurement("zupt", np.asarray(v_ned_mps, dtype=float).copy(), H, np.eye(3) * var)


def sway_displacement(displacement_ne_m: np.ndarray, sigma_m: float) -> Measurement:
    """``displacement_ne_m``: estimated position minus the anchor, north and east, m."""
    H = _rows(2)
    H[:, POS.start : POS.start + 2] = np.eye(2)
    H[:, ANCHOR.start : ANCHOR.start + 2] = -np.eye(2)
    var = _variance(sigma_m)
    if var is None:
        return refused("sway_displacement", H)
    return Measurement("sway_displacement", np.asarray(displacement_ne_m, dtype=float), H, np.eye(2) * var)


def height_hold(height_m: float, reference_m: float, sigma_m: float) -> Measurement:
    H = _rows(1)
    H[0, POS.start + 2] = 1.0  # dp_D; the estimate's down position minus the reference's
    var = _variance(sigma_m)
    if var is None:
        return refused("height_hold", H)
    return Measurement("height_hold", np.array([reference_m - height_m]), H, np.array([[var]]))


# The aids (one record at a time, from outside) on Python floats and in closed form: numpy's
# per-call cost on 2- and 3-element arrays was most of their cost.
def _all_finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def speed_course(
    v_ned_mps: np.ndarray, record: SpeedCourse, sog_sigma_mps: float, cog_sigma_rad: float
) -> Measurement:
    """``v_ned_mps``: the estimate at the record's time."""
    H = _H_SPEED_COURSE
    vn, ve = _fl(v_ned_mps)[:2]
    along = _variance(sog_sigma_mps)
    if (
        along is None
        or _bad_record(record)
        or not (abs(vn) < _SPEED_EST_MAX_MPS and abs(ve) < _SPEED_EST_MAX_MPS)
        or not 0.0 <= cog_sigma_rad <= math.pi
    ):
        return refused("speed_course", H)
    sog = float(record.sog_mps)
    c, s = math.cos(record.cog_rad), math.sin(record.cog_rad)
    across = max(along, _variance(sog * cog_sigma_rad) or 0.0)
    # R = Rot diag(along, across) Rot^T, Rot = [[c, -s], [s, c]], term by term as the products
    ca, sa, cb, sb = c * along, s * along, c * across, s * across
    r00, r01, r10, r11 = ca * c + sb * s, ca * s - sb * c, sa * c - cb * s, sa * s + cb * c
    y0, y1 = vn - sog * c, ve - sog * s
    if not _all_finite(y0, y1, r00, r01, r10, r11):
        return refused("speed_course", H)
    return Measurement("speed_course", np.array([y0, y1]), H, np.array([[r00, r01], [r10, r11]]))


def position(lla_est: np.ndarray, record: Position, default_sigma_m: float) -> Measurement:
    """``lla_est``: (lat, lon rad, height m) of the estimate at the record's time."""
    H = _H_POSITION
    lat, lon, h = _fl(lla_est)
    var = _variance(default_sigma_m if record.horizontal_sigma_m is None else record.horizontal_sigma_m)
    if (
        var is None
        or _bad_record(record)
        or not abs(lat) < math.pi
        or not (abs(lon) < _LENGTH_EST_MAX_M and abs(h) < _LENGTH_EST_MAX_M)
    ):
        return refused("position", H)
    rm, rn = radii_m_scalar(lat)
    y0 = (lat - record.latitude_rad) * (rm + h)
    y1 = ((lon - record.longitude_rad + math.pi) % (2 * math.pi) - math.pi) * (rn + h) * math.cos(lat)
    if not _all_finite(y0, y1):
        return refused("position", H)
    return Measurement("position", np.array([y0, y1]), H, np.array([[var, 0.0], [0.0, var]]))


def water_speed(
    C_bn: np.ndarray, v_ned_mps: np.ndarray, current_ne_mps: np.ndarray, record: WaterSpeed, sigma_mps: float
) -> Measurement:
    """Fore-axis speed through water of the estimate, (C_bn (v - current))_x, against the log's."""
    H = _rows(1)
    C = _fl(C_bn)
    v, current = _fl(v_ned_mps), _fl(current_ne_mps)
    var = _variance(sigma_mps)
    if (
        var is None
        or _bad_record(record)
        or not all(abs(x) < 1.0 + 1e-6 for x in C)  # a rotation's entries are within 1
        or not all(abs(x) < _SPEED_EST_MAX_MPS for x in (*v, *current))
    ):
        return refused("water_speed", H)
    r0, r1, r2 = C[:3]  # C_bn's first row: the fore axis in NED
    u0, u1, u2 = v[0] - current[0], v[1] - current[1], v[2]  # velocity relative to the water
    row = [0.0] * N_STATES
    row[VEL] = (r0, r1, r2)
    # C_bn_est = C_bn (I - [phi x]): d(C_bn v)/d(phi) = C_bn [v x], its first row r [u x]
    row[PHI] = (r1 * u2 - r2 * u1, r2 * u0 - r0 * u2, r0 * u1 - r1 * u0)
    row[CURRENT] = (-r0, -r1)
    H = np.array([row])
    y0 = r0 * u0 + r1 * u1 + r2 * u2 - record.stw_mps
    if not math.isfinite(y0):
        return refused("water_speed", H)
    return Measurement("water_speed", np.array([y0]), H, np.array([[var]]))


@dataclass(frozen=True)
class Offset:
    """What :class:`Reacquisition` found in a run of rejected records: the innovation's
    offset at the last record and its drift per second (each in the measurement's units,
    per row), with the residual chi-square of the fit."""

    offset: np.ndarray
    drift_per_s: np.ndarray
    chi2: float


class Reacquisition:
    """Consecutive gate-rejected records of one kind (at most ``n``, spanning at most
    ``window_s`` of data): when ``n`` of them agree with each other, :meth:`rejected`
    returns their :class:`Offset`. A used record (:meth:`clear`) ends the run.

    Agreement: the innovations y_i (rows m, noise R_i, at times t_i) fit y = a + b (t - t_n)
    (an estimate that is off, and drifting off at the rate of its velocity error) with a
    generalised least-squares residual chi-square (m n - 2 m degrees of freedom) below the
    gate's quantile. The estimate's own error between the records is smooth over the few
    seconds of a run (the line takes it), so R alone is the residual's noise."""

    def __init__(self, n: int, window_s: float, gate_probability: float) -> None:
        if n < 3:
            raise ValueError("re-acquisition needs at least 3 records (an offset and a drift are fitted)")
        self.n = n
        self.window_s = window_s
        self.gate_probability = gate_probability
        self._run: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=n)

    def clear(self) -> None:
        self._run.clear()

    def rejected(self, t_s: float, z: Measurement) -> Offset | None:
        """A record ``z`` (at data time ``t_s``) the gate rejected: the run's offset when
        ``n`` consistent ones are in hand (the run then starts over), else None."""
        if not (np.all(np.isfinite(z.y)) and np.all(np.isfinite(z.R))):
            return None
        run = self._run
        while run and t_s - run[0][0] > self.window_s:
            run.popleft()
        run.append((t_s, z.y, z.R))
        if len(run) < self.n:
            return None
        found = _fit_offset(list(run))
        if found.chi2 > chi2_threshold(self.gate_probability, len(z.y) * (len(run) - 2)):
            return None  # they scatter: bad aids, not a wrong estimate
        run.clear()
        return found


def _fit_offset(run: list[tuple[float, np.ndarray, np.ndarray]]) -> Offset:
    """Generalised least squares of y_i = a + b (t_i - t_last) (see :class:`Reacquisition`)."""
    m = len(run[0][1])
    t_last = run[-1][0]
    N = np.zeros((2 * m, 2 * m))
    rhs = np.zeros(2 * m)
    rows = []
    for t, y, R in run:
        A = np.hstack([np.eye(m), (t - t_last) * np.eye(m)])
        W = np.linalg.inv(R)
        N += A.T @ W @ A
        rhs += A.T @ W @ y
        rows.append((A, W, y))
    theta = np.linalg.lstsq(N, rhs, rcond=None)[0]  # records at one time (two sources): no drift, b = 0
    chi2 = sum(float((y - A @ theta) @ W @ (y - A @ theta)) for A, W, y in rows)
    return Offset(theta[:m], theta[m:], chi2)
