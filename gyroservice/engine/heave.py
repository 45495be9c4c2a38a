"""Heave, surge and sway at the output reference point: a real-time band-pass double
integration of the specific force.

Conventions (what every output of the motion reads):

- ``heave_m``: the reference point's vertical displacement from its mean, m, **up
  positive** (TSS1's "positive when elevated"); ``heave_rate_mps`` its rate, m/s, up positive;
- ``surge_m``, ``sway_m``: its horizontal displacement from its mean, m, along the
  vessel's heading (forward positive) and across it (starboard positive), level axes;
- ``accel_up_mps2``: the vertical acceleration (gravity removed) at the IMU, m/s^2, up
  positive; ``accel_horizontal_mps2`` the magnitude of the horizontal one.

The filter. The specific force ``f_b`` is turned into NED with the attitude of each sample
(the engine's C_b^n at the block's start carried with the gyro), gravity and the
Coriolis / transport terms of a known velocity are removed: ``a_n = C_b^n f_b + g_n - (2
w_ie + w_en) x v``. The vertical and the level forward/starboard components are
double-integrated through the displacement filter ``G(s) = H(s) / s^2`` with the
high-pass

    H(s) = s^3 (s + 4a) / (s + a)^4,

whose complement ``1 - H = (6 a^2 s^2 + 4 a^3 s + a^4) / (s + a)^4`` falls as ``6 (a /
w)^2``: at the longest period of the band (``period_max_s``) the error (amplitude and
phase together, ``|1 - H|``) is ``TOLERANCE`` (5 %), and less at shorter periods. The
triple zero at DC makes a constant accelerometer bias, a wrong gravity, leave no
offset (a bias drifting at ``r`` m/s^3 leaves ``4 r / a^3``: 9 mm for 20 ug an hour at
the default band); the fourth-order pole sets the settling time
(:attr:`HeaveFilter.settle_s`). A second-order Butterworth low-pass whose error at
``period_min_s`` is also ``TOLERANCE`` trims vibration (dropped when it would sit above
0.4 of the sample rate: the double integration is already a low-pass of 40 dB a decade).
Both are made continuous, then by the bilinear transform (scipy), run as second-order
sections with state kept between blocks (``sosfilt`` with ``zi``), so any split of the
samples into blocks gives the same numbers.

The lever arm. The reference point sits at ``C_v^n r_v`` from the IMU (rigid hull). Its
displacement is the IMU's plus that offset; the offset goes through ``H`` (the same
band-pass a displacement sees through the acceleration chain), its rate ``C_b^n (w_b x
r_b)`` likewise for the heave rate: no angular acceleration (a differentiated gyro) is
needed, and the mean offset of a hull with a list is removed as the mean heave is.

Settling: the filter starts at rest (zero state, gravity removed by the model): what is
not at rest at the start, the hull's vertical speed ``v0`` and the bias ``b``, leaves a
transient of the order of ``v0 / a + b / a^2`` that decays with the poles (starting from
the first sample's acceleration instead would leave ``a0 / a^2``, the wave's acceleration:
a hundred times more). :attr:`HeaveFilter.settle_s`
is when the slowest mode's envelope ``exp(-a t) sum_k (a t)^k / k!`` (k < 4) has fallen to
``SETTLE_RESIDUE``; the samples before it are flagged ``settled = False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation

from ..earth import Site
from ..snapshot import Motion
from .mounting import Mounting

#: |1 - H| at the band's edges: the filter's own error (amplitude and phase), fraction
TOLERANCE = 0.05
#: the start transient's residue (of its size) at which the output is called settled: a
#: heave h at period 2 pi / w leaves a transient of about h w / a (module docstring)
SETTLE_RESIDUE = 1e-4
#: the attitude is carried with the gyro in segments of this many samples (one rotation
#: vector each: at a hull's rates the non-commuting part is far below 1e-6 rad)
SEGMENT_SAMPLES = 10


@dataclass(frozen=True)
class HeaveOptions:
    """The period band (s) over which the heave is within :data:`TOLERANCE` of the truth
    by the filter's design (``[heave]``)."""

    period_min_s: float = 2.0
    period_max_s: float = 25.0

    def __post_init__(self) -> None:
        if not (0.0 < self.period_min_s < self.period_max_s):
            raise ValueError(
                f"heave band: need 0 < period_min_s < period_max_s (got {self.period_min_s:g}, "
                f"{self.period_max_s:g})"
            )


def high_pass_corner_rad_s(period_max_s: float, tolerance: float = TOLERANCE) -> float:
    """The ``a`` (rad/s) of ``H`` whose ``|1 - H(j w)|`` is ``tolerance`` at ``w = 2 pi /
    period_max_s`` (|1 - H| grows with a: bisection)."""
    w = 2.0 * math.pi / period_max_s

    def err(a: float) -> float:
        s = 1j * w
        return abs((6 * a * a * s * s + 4 * a**3 * s + a**4) / (s + a) ** 4)

    lo, hi = 0.0, w
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if err(mid) < tolerance else (lo, mid)
    return lo


def low_pass_corner_rad_s(period_min_s: float, tolerance: float = TOLERANCE) -> float:
    """The corner (rad/s) of a second-order Butterworth low-pass whose ``|1 - L(j w)|`` is
    ``tolerance`` at ``w = 2 pi / period_min_s``."""
    w = 2.0 * math.pi / period_min_s

    def err(wc: float) -> float:
        s = 1j * w / wc
        return abs(1.0 - 1.0 / (s * s + math.sqrt(2.0) * s + 1.0))

    lo, hi = w, 1e4 * w
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if err(mid) < tolerance else (mid, hi)
    return hi


def settle_time_s(a_rad_s: float, residue: float = SETTLE_RESIDUE) -> float:
    """When ``exp(-a t) (1 + a t + (a t)^2 / 2 + (a t)^3 / 6)`` reaches ``residue``, s."""
    x = 1.0
    while math.exp(-x) * (1 + x + x * x / 2 + x**3 / 6) > residue:
        x += 0.01
    return x / a_rad_s


@dataclass(frozen=True)
class HeaveDesign:
    """The filters of one band at one sample rate, as second-order sections."""

    a_rad_s: float
    #: None: no low-pass (its corner would be above 0.4 of the sample rate)
    low_pass_rad_s: float | None
    #: acceleration -> displacement, acceleration -> velocity, displacement -> displacement
    sos_disp: np.ndarray
    sos_rate: np.ndarray
    sos_hp: np.ndarray
    settle_s: float


def design(rate_hz: float, options: HeaveOptions) -> HeaveDesign:
    """The sections of ``G = H L / s^2``, ``s G`` and ``H L`` at ``rate_hz``."""
    a = high_pass_corner_rad_s(options.period_max_s)
    wc: float | None = low_pass_corner_rad_s(options.period_min_s)
    assert wc is not None
    if wc > 0.4 * 2.0 * math.pi * rate_hz:
        wc = None
    poles: list[complex] = [complex(-a)] * 4
    gain = 1.0
    if wc is not None:
        poles += [wc * complex(-1.0, 1.0) / math.sqrt(2.0), wc * complex(-1.0, -1.0) / math.sqrt(2.0)]
        gain = wc * wc

    def sos(n_zeros_at_0: int) -> np.ndarray:
        zeros = [0.0] * n_zeros_at_0 + [-4.0 * a]
        z, p, k = signal.bilinear_zpk(np.array(zeros), np.array(poles), gain, rate_hz)
        return np.asarray(signal.zpk2sos(z, p, k))

    return HeaveDesign(a, wc, sos(1), sos(2), sos(3), settle_time_s(a))


@dataclass(frozen=True)
class MotionBlock:
    """The motion of every sample of a block (each ``(n,)``; units and signs in the module
    docstring); ``settled``: the filter is past its settling time at that sample."""

    heave_m: np.ndarray
    heave_rate_mps: np.ndarray
    surge_m: np.ndarray
    sway_m: np.ndarray
    accel_up_mps2: np.ndarray
    accel_horizontal_mps2: np.ndarray
    settled: np.ndarray

    def at(self, i: int) -> Motion | None:
        """Sample ``i``'s :class:`~gyroservice.snapshot.Motion` (None: not finite)."""
        values = (
            float(self.heave_m[i]),
            float(self.heave_rate_mps[i]),
            float(self.surge_m[i]),
            float(self.sway_m[i]),
            float(self.accel_up_mps2[i]),
            float(self.accel_horizontal_mps2[i]),
        )
        if not all(math.isfinite(v) for v in values):
            return None
        return Motion(*values, settled=bool(self.settled[i]))


class HeaveFilter:
    """Heave, surge and sway at the reference point of ``mounting``, from blocks of IMU
    samples (module docstring). Synchronous, numpy/scipy only."""

    def __init__(self, rate_hz: float, options: HeaveOptions, mounting: Mounting, site: Site) -> None:
        self.rate_hz = float(rate_hz)
        self.options = options
        self.mounting = mounting
        self.design = design(self.rate_hz, options)
        self._settle_n = int(math.ceil(self.design.settle_s * self.rate_hz))
        self._g_down_mps2 = site.gravity_mps2
        self._w_ie_n = np.asarray(site.earth_rate_ned_rad_s, dtype=float)
        self._r_b_m = mounting.C_vb @ np.asarray(mounting.lever_arm_v_m, dtype=float)
        self._has_arm = bool(np.any(self._r_b_m))
        self.reset()

    @property
    def settle_s(self) -> float:
        """Time from the start (or a restart) to a settled output, s."""
        return self.design.settle_s

    @property
    def samples(self) -> int:
        """Samples since the start (or the last reset)."""
        return self._n

    def reset(self) -> None:
        """Forget the state (a gap in the attitude or the data): settling starts again."""
        self._n = 0
        self._zi: dict[str, np.ndarray] = {}

    def _run(self, name: str, sos: np.ndarray, x: np.ndarray) -> np.ndarray:
        zi = self._zi.get(name)
        if zi is None:  # at rest before the start (module docstring: settling)
            zi = np.zeros((len(sos), 2, x.shape[1]))
        y, self._zi[name] = signal.sosfilt(sos, x, axis=0, zi=zi)
        return np.asarray(y)

    def attitudes(self, C_nb_start: np.ndarray, gyro_rad_s: np.ndarray) -> Rotation:
        """C_b^n after each sample of the block (a Rotation of n), from ``C_nb_start`` (the
        attitude before the block's first sample) and the gyro (rad/s, body FRD, inertial:
        the local NED frame's turn with the Earth is taken out)."""
        n = len(gyro_rad_s)
        dth = np.asarray(gyro_rad_s, dtype=float) / self.rate_hz
        seg = np.arange(n) // SEGMENT_SAMPLES
        alpha = np.cumsum(dth, axis=0)
        starts = np.arange(0, n, SEGMENT_SAMPLES)
        before = np.concatenate([np.zeros((1, 3)), alpha[starts[1:] - 1]])  # the sum before each segment
        local = alpha - before[seg]
        ends = np.minimum(starts + SEGMENT_SAMPLES, n) - 1
        seg_rot = Rotation.from_rotvec(local[ends])
        start_rots = [Rotation.from_matrix(np.asarray(C_nb_start, dtype=float))]
        for k in range(len(starts) - 1):
            start_rots.append(start_rots[-1] * seg_rot[k])
        first = Rotation.concatenate(start_rots)
        # NED turns with the Earth under the gyro's inertial rate: C_n(0)^n(t) = exp(-[w_ie x] t)
        earth = Rotation.from_rotvec(-np.outer(np.arange(1, n + 1) / self.rate_hz, self._w_ie_n))
        return earth * (first[seg] * Rotation.from_rotvec(local))

    def process(
        self,
        accel_b_mps2: np.ndarray,
        gyro_b_rad_s: np.ndarray,
        C_nb_start: np.ndarray,
        v_ned_mps: np.ndarray | None = None,
    ) -> MotionBlock:
        """The motion of each sample of a block: specific force (m/s^2) and rate (rad/s),
        both ``(n, 3)`` in IMU FRD; ``C_nb_start`` C_b^n before the first sample;
        ``v_ned_mps`` the IMU's velocity over the block (NED m/s, None: at rest), for the
        Coriolis and transport terms."""
        f = np.asarray(accel_b_mps2, dtype=float)
        w = np.asarray(gyro_b_rad_s, dtype=float)
        n = len(f)
        rot = self.attitudes(C_nb_start, w)
        C = rot.as_matrix()  # (n, 3, 3) C_b^n
        a_n = np.einsum("nij,nj->ni", C, f)
        a_n[:, 2] += self._g_down_mps2
        if v_ned_mps is not None:
            v = np.asarray(v_ned_mps, dtype=float)
            a_n -= np.cross(2.0 * self._w_ie_n, v)  # transport rate: ~1e-6 rad/s, left out
        # the vessel's heading (C_v^n = C_b^n C_v^b), for the level forward / starboard axes
        C_vn = C @ self.mounting.C_vb
        psi = np.arctan2(C_vn[:, 1, 0], C_vn[:, 0, 0])
        c, s = np.cos(psi), np.sin(psi)
        acc = np.column_stack([c * a_n[:, 0] + s * a_n[:, 1], -s * a_n[:, 0] + c * a_n[:, 1], -a_n[:, 2]])
        d = self.design
        disp = self._run("disp", d.sos_disp, acc)
        rate_up = self._run("rate", d.sos_rate, acc[:, 2:3])[:, 0]
        if self._has_arm:
            off_n = C @ self._r_b_m  # (n, 3) NED
            off = np.column_stack(
                [c * off_n[:, 0] + s * off_n[:, 1], -s * off_n[:, 0] + c * off_n[:, 1], -off_n[:, 2]]
            )
            disp = disp + self._run("arm", d.sos_hp, off)
            off_rate_up = -np.einsum("nj,nj->n", C[:, 2, :], np.cross(w, self._r_b_m))
            rate_up = rate_up + self._run("arm_rate", d.sos_hp, off_rate_up[:, None])[:, 0]
        counts = self._n + np.arange(1, n + 1)
        self._n += n
        return MotionBlock(
            disp[:, 2],
            rate_up,
            disp[:, 0],
            disp[:, 1],
            acc[:, 2],
            np.hypot(acc[:, 0], acc[:, 1]),
            counts >= self._settle_n,
        )


__all__ = [
    "SETTLE_RESIDUE",
    "TOLERANCE",
    "HeaveDesign",
    "HeaveFilter",
    "HeaveOptions",
    "MotionBlock",
    "design",
    "high_pass_corner_rad_s",
    "low_pass_corner_rad_s",
    "settle_time_s",
]
