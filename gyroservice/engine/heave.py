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
Coriolis term of a known velocity are removed: ``a_n = C_b^n f_b + g_n - 2 w_ie x v``,
and integrated into a velocity (exactly: a sample is the mean over its interval). That
velocity, turned into the level forward / starboard / up axes of the vessel's heading, is
integrated once more through the displacement filter ``G(s) = H(s) / s`` (and its rate
through ``H``) with the high-pass

    H(s) = s^3 (s + 4a) / (s + a)^4,

whose complement ``1 - H = (6 a^2 s^2 + 4 a^3 s + a^4) / (s + a)^4`` falls as ``6 (a /
w)^2``: at the longest period of the band (``period_max_s``) the error (amplitude and
phase together, ``|1 - H|``) is ``TOLERANCE`` (5 %), and less at shorter periods. The
triple zero at DC makes a constant accelerometer bias, a wrong gravity, leave no
offset (a bias drifting at ``r`` m/s^3 leaves ``4 r / a^3``: 18 mm for 20 ug an hour at
the default band); the fourth-order pole sets the settling time
(:attr:`HeaveFilter.settle_s`). A second-order Butterworth low-pass whose error at
``period_min_s`` is also ``TOLERANCE`` trims vibration (dropped when it would sit above
0.4 of the sample rate: the double integration is already a low-pass of 40 dB a decade).
Both are made continuous, then by the bilinear transform (scipy), run as second-order
sections with state kept between blocks (``sosfilt`` with ``zi``), so any split of the
samples into blocks gives the same numbers.

The lever arm. The reference point sits at ``C_v^n r_v`` from the IMU (rigid hull) and
moves at ``v_imu + C_b^n (w_b x r_b)``: the lever arm's velocity is added to the IMU's
before the filter, so no angular acceleration (a differentiated gyro) is needed, and the
mean offset of a hull with a list is removed as the mean heave is.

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
#: blocks up to this many samples are filtered by their precomputed linear map (_Sections)
SMALL_BLOCK = 128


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
    #: velocity -> displacement (``H L / s``), velocity -> velocity (``H L``)
    sos_disp: np.ndarray
    sos_rate: np.ndarray
    settle_s: float


def design(rate_hz: float, options: HeaveOptions) -> HeaveDesign:
    """The sections of ``G = H L / s`` and ``H L`` at ``rate_hz``."""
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

    return HeaveDesign(a, wc, sos(2), sos(3), settle_time_s(a))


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
        self._disp = _Sections(self.design.sos_disp)
        self._rate = _Sections(self.design.sos_rate)
        self._settle_n = int(math.ceil(self.design.settle_s * self.rate_hz))
        self._g_down_mps2 = site.gravity_mps2
        self._w_ie_n = np.asarray(site.earth_rate_ned_rad_s, dtype=float)
        self._r_b_m = (mounting.C_vb @ np.asarray(mounting.lever_arm_v_m, dtype=float)).tolist()
        self._C_vb_col0 = mounting.C_vb[:, 0].copy()  # C_v^n's first column is C_b^n times it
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
        self._v_n = np.zeros(3)  # the integrated velocity, NED m/s (from rest at the start)

    def _run(self, name: str, sections: _Sections, x: np.ndarray) -> np.ndarray:
        z = self._zi.get(name)
        if z is None:  # at rest before the start (module docstring: settling)
            z = np.zeros((2 * len(sections.sos), x.shape[1]))
        y, self._zi[name] = sections.run(x, z)
        return y

    def attitudes(self, C_nb_start: np.ndarray, gyro_rad_s: np.ndarray) -> np.ndarray:
        """C_b^n after each sample of the block, ``(n, 3, 3)``, from ``C_nb_start`` (the
        attitude before the block's first sample) and the gyro (rad/s, body FRD, inertial:
        the Earth's rate is taken out in body axes, segment by segment)."""
        n = len(gyro_rad_s)
        dth = np.asarray(gyro_rad_s, dtype=float) * (1.0 / self.rate_hz)
        out = np.empty((n, 3, 3))
        C0 = np.asarray(C_nb_start, dtype=float)
        earth = self._w_ie_n * (1.0 / self.rate_hz)
        for k in range(0, n, SEGMENT_SAMPLES):
            phi = np.cumsum(dth[k : k + SEGMENT_SAMPLES] - C0.T @ earth, axis=0)
            out[k : k + SEGMENT_SAMPLES] = C0 @ _rodrigues(phi)
            C0 = out[min(k + SEGMENT_SAMPLES, n) - 1]
        return out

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
        Coriolis term."""
        f = np.asarray(accel_b_mps2, dtype=float)
        w = np.asarray(gyro_b_rad_s, dtype=float)
        n = len(f)
        C = self.attitudes(C_nb_start, w)  # (n, 3, 3) C_b^n
        a_n = np.einsum("nij,nj->ni", C, f)
        a_n[:, 2] += self._g_down_mps2
        if v_ned_mps is not None:
            a_n -= np.cross(2.0 * self._w_ie_n, np.asarray(v_ned_mps, dtype=float))
        v_n = np.cumsum(a_n, axis=0) * (1.0 / self.rate_hz) + self._v_n
        self._v_n = v_n[-1].copy()
        if self._has_arm:  # the reference point's velocity: + C_b^n (w x r_b)
            rx, ry, rz = self._r_b_m
            wxr = np.column_stack(
                [w[:, 1] * rz - w[:, 2] * ry, w[:, 2] * rx - w[:, 0] * rz, w[:, 0] * ry - w[:, 1] * rx]
            )
            v_n = v_n + np.einsum("nij,nj->ni", C, wxr)
        # the vessel's heading (C_v^n = C_b^n C_v^b), for the level forward / starboard axes
        c_vn0 = C @ self._C_vb_col0
        norm = np.hypot(c_vn0[:, 0], c_vn0[:, 1])
        c, s = c_vn0[:, 0] / norm, c_vn0[:, 1] / norm
        lvl_v = np.column_stack([c * v_n[:, 0] + s * v_n[:, 1], -s * v_n[:, 0] + c * v_n[:, 1], -v_n[:, 2]])
        disp = self._run("disp", self._disp, lvl_v)
        rate_up = self._run("rate", self._rate, lvl_v[:, 2:3])[:, 0]
        acc_h = np.hypot(a_n[:, 0], a_n[:, 1])
        counts = self._n + np.arange(1, n + 1)
        self._n += n
        return MotionBlock(
            disp[:, 2], rate_up, disp[:, 0], disp[:, 1], -a_n[:, 2], acc_h, counts >= self._settle_n
        )


class _Sections:
    """Second-order sections run on blocks with their state (``sosfilt``'s ``zi``, flat:
    ``(2 * sections, channels)``). A block of at most :data:`SMALL_BLOCK` samples goes
    through the block's linear map (``y = P z + T x``, ``z' = M z + N x``: the responses of
    ``sosfilt`` itself to each unit state and each unit sample, made once per block
    length), sparing sosfilt's per-call cost at the daemon's small reads; a longer one
    through ``sosfilt``. Both are the same linear map (to rounding)."""

    def __init__(self, sos: np.ndarray) -> None:
        self.sos = sos
        self._maps: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    def _map(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        m = self._maps.get(n)
        if m is None:
            k = len(self.sos)
            dim = 2 * k
            eye_z = np.eye(dim).reshape(dim, k, 2).transpose(1, 2, 0)  # (k, 2, dim): one unit state each
            P, Mz = signal.sosfilt(self.sos, np.zeros((n, dim)), axis=0, zi=eye_z)
            T, Nz = signal.sosfilt(self.sos, np.eye(n), axis=0, zi=np.zeros((k, 2, n)))
            m = (
                np.asarray(P),
                np.asarray(Mz).reshape(dim, dim),
                np.asarray(T),
                np.asarray(Nz).reshape(dim, n),
            )
            if len(self._maps) < 8:  # the daemon's reads come in a few lengths
                self._maps[n] = m
        return m

    def run(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y, z')`` of the block ``x`` (n, channels) from the state ``z``."""
        n = len(x)
        if n > SMALL_BLOCK:
            k = len(self.sos)
            y, zf = signal.sosfilt(self.sos, x, axis=0, zi=z.reshape(k, 2, -1))
            return np.asarray(y), np.asarray(zf).reshape(2 * k, -1)
        P, M, T, N = self._map(n)
        return P @ z + T @ x, M @ z + N @ x


def _rodrigues(phi: np.ndarray) -> np.ndarray:
    """exp([phi x]) of each rotation vector of ``phi`` (m, 3): ``(m, 3, 3)``."""
    th2 = np.einsum("ij,ij->i", phi, phi)
    small = th2 < 1e-6
    th = np.sqrt(th2)
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = phi[:, 0], phi[:, 1], phi[:, 2]
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -z, y, -x
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = z, -y, x
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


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
