"""Bias steps of the sensor: a gyro or accelerometer bias that jumps during an alignment
or at rest during navigation is detected and reported, not silently absorbed.

What stays constant. On a base fixed to the Earth the gyros measure the Earth rate plus
their bias and the accelerometers gravity plus theirs, both constant in the body; a bias
step is a step in the body-frame means. On a disturbed base (rocking, engine vibration,
quantised increments) the 1 s block means carry the disturbance too, but its effect on a
mean over L blocks falls with L (vibration averages out; rocking and carried quantisation
have a bounded integral), while a step stays. So the detector works on 1 s block means in
the body frame and judges every difference against the *measured* noise of means at that
time scale, never against the per-sample scatter.

Test (a windowed GLR on block means for a step of unknown time, at octave scales). At
every new block and for each scale L in ``SCALES_BLOCKS`` (4 .. 128 s) the mean of the last
L blocks (the test segment) is compared with the mean of the up to ``REF_RATIO`` * L blocks
before it (the reference), per channel (3 gyro, 3 accelerometer axes, body FRD: a bias
steps on one sensor):

    z = (m_test - m_ref) / sqrt(s2(L) + s2(r))

with s2(s) the variance of an s-block mean: the Allan variance of the block means at that
scale, measured on the data *before* the test segment (so a step is never judged against
a noise it inflated itself), extrapolated to scales not yet measured with the slope of the
measured curve (white: -1, flicker: 0, random walk: +1; never falling faster than
white), and never below the
sensor profile's white noise and bias instability when a profile is given. An alarm needs
|z| >= ``Z_THRESHOLD`` and both halves of the test segment off the reference in the same
direction (each by at least half the threshold): a knock or glitch in one block moves one
half only and is not a step.

Tilt is not a bias step. A tilt of the base (a vehicle settling by 0.1-0.3 deg) moves
gravity and the Earth rate in the body by up to 5000 ug and 0.08 deg/h, but the gyros see
the rotation; a bias step has none. A raw alarm is therefore re-tested on the means
*transported* to the reference attitude with the gyros' own net rotation (small-angle:
v_ref = v_body + phi x v_body, phi the rotation since the reference, with the reference
mean rate removed), with the noise curve of the transported series; only an alarm that
survives is a bias step ("a tilt seen by the gyros" otherwise, counted, logged at info).

What is detectable. A T-second mean of a white gyro has the noise ARW/sqrt(T); the best a
detector can do for a step of size d at a known time after it is z = d sqrt(T)/ARW with a
known pre-step mean, so a step is seen after T >= (z_h ARW / d)^2 at the false-alarm
rate's threshold z_h (``Z_THRESHOLD`` = 5.6: <= 0.1 % false alarms per hour of white
data over the six channels and six scales, benchmarks/fault_bench.py). For a FOG with
ARW 0.001 deg/sqrt(h) and a 0.02 deg/h step that is T >= 280 s: a 0.02 deg/h step within
60 s is beyond physics for that gyro (within 60 s the ideal test sees 0.043 deg/h half the time); at
ARW 0.0005 deg/sqrt(h) T >= 71 s, so even the ideal test sees it within 60 s in fewer
than half the cases. An accelerometer with VRW 10 ug/sqrt(Hz) sees 300 ug
in a few seconds. docs/design/alignment.md "Bias steps" has the measured delays and rates.

Units: gyro in rad/s internally, reported in deg/h; accelerometer in m/s^2, reported in ug;
times in s of data time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .constants import MPS2_PER_UG, RAD_S_PER_DPH

if TYPE_CHECKING:
    from .sensor_profile import SensorProfile
    from .samples import ImuBlock

log = logging.getLogger("gyroservice.faults")

#: Block length of the means the detector tests, s.
BLOCK_S = 1.0
#: Test-segment lengths, blocks (octaves): the shortest rejects nothing but sub-second
#: events, the longest sets the smallest step seen (its noise is s2(128)).
SCALES_BLOCKS = (4, 8, 16, 32, 64, 128)
#: The reference before a test segment of L blocks is up to this many times L.
REF_RATIO = 4
#: |z| of an alarm: <= 0.1 % false alarms per hour of white noise (6 channels x 6 scales;
#: ~3e-5 per 300 s window), from benchmarks/fault_bench.py's white-noise Monte Carlo (the
#: Gaussian max model fitted to it: 5.44-5.58 for 0.1 %/h), not fitted to any test's data.
Z_THRESHOLD = 5.6
#: Blocks of history before a test segment before any test: the noise curve needs them.
MIN_HISTORY_BLOCKS = 64
#: An Allan variance at scale s is used as measured when it has this many positions per
#: s (overlapping estimate; about this many degrees of freedom): fewer, it is extrapolated
#: from the shorter scales (a noise estimate with few degrees of freedom would make the
#: far tail of z heavy and the false alarms many).
MIN_POSITIONS_PER_SCALE = 16
#: ... and the scale the curve is extrapolated from needs this many (module docstring).
BASE_POSITIONS_PER_SCALE = 64
#: ... and raises the extrapolated curve where it is more than this many times above it.
MEASURED_RAISE = 2.0
#: A flicker floor fitted to the measured octaves is kept when this many standard errors.
FLICKER_Z = 2.0
#: A test at scale L needs the noise measured (not extrapolated) up to L / this.
MEASURED_SCALE_RATIO = 8
#: The gyro channels are tested from this scale up (blocks): a rotation of the base (a
#: gust, a step on the deck) lasts seconds and, shorter than half of it, moves one half of
#: a test segment only; a gyro bias step small enough to matter needs minutes anyway
#: ((z ARW / d)^2 s, module docstring).
MIN_GYRO_SCALE_BLOCKS = 16
#: Noise curves are recomputed every this many blocks (they move slowly), and the test
#: runs every ``TEST_EVERY_BLOCKS`` (a step is seen at most that much later): the cost
#: stays a few percent of a still hour's replay.
NOISE_EVERY_BLOCKS = 16
TEST_EVERY_BLOCKS = 2
#: History kept, blocks (oldest dropped): bounds memory and cost.
MAX_HISTORY_BLOCKS = 2048
#: A change the gyros' rotation explains to within this fraction (of the change that
#: rotation predicts on the accelerometers) is a tilt of the base: what a real tilt leaves
#: (lever arm, scale factor, the rotation's own noise) is ~10 % on the real recording.
TILT_RESIDUAL_FRACTION = 0.2

_AXES = ("x", "y", "z")
_OCTAVES = tuple(2**k for k in range(0, 10))  # 1 .. 512 blocks (REF_RATIO * 128)
_OCT = np.asarray(_OCTAVES)


@dataclass(frozen=True)
class BiasStep:
    """A detected bias step: which sensor and body axis (FRD), its size (deg/h or ug, the
    post-step mean minus the reference), the test's z, the estimated time of the step
    (start of the test segment, s) and the time it was detected (s)."""

    sensor: str  # "gyro" | "accel"
    axis: str  # "x" | "y" | "z" (body FRD)
    step: float
    unit: str  # "deg/h" | "ug"
    z: float
    t_step_s: float
    t_detected_s: float
    scale_s: float

    def describe(self) -> str:
        return (f"{self.sensor} {self.axis} bias step of {self.step:+.3g} {self.unit} at t = {self.t_step_s:.1f} s "
                f"(seen at t = {self.t_detected_s:.1f} s, {self.scale_s:.0f} s means, {abs(self.z):.1f} sigma)")

    def as_dict(self) -> dict[str, Any]:
        return {"sensor": self.sensor, "axis": self.axis, "step": self.step, "unit": self.unit,
                "z": self.z, "t_step_s": self.t_step_s, "t_detected_s": self.t_detected_s,
                "scale_s": self.scale_s}


def allan_variance_curve(x: np.ndarray, scales: tuple[int, ...] = _OCTAVES) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan variance of the rows of ``x`` (blocks, channels) at each scale
    (blocks): the variance of one s-block mean for white noise. Returns (var (scales,
    channels), positions per scale); a scale without two full means has var nan."""
    n, k = x.shape
    cs = np.zeros((n + 1, k))
    np.cumsum(x, axis=0, out=cs[1:])
    var = np.full((len(scales), k), np.nan)
    pos = np.zeros(len(scales), dtype=int)
    for i, s in enumerate(scales):
        if n < 2 * s:
            continue
        d = (cs[2 * s:] - 2.0 * cs[s:n + 1 - s] + cs[:n + 1 - 2 * s]) / s
        var[i] = 0.5 * np.mean(d * d, axis=0)
        pos[i] = d.shape[0]
    return var, pos


def noise_curve(var: np.ndarray, pos: np.ndarray, floor: np.ndarray | None = None,
                gate_flicker: bool = False) -> np.ndarray:
    """Variance of an s-block mean at every octave scale from a measured Allan curve
    ``var`` (..., octaves, channels) with ``pos`` (..., octaves) positions.

    The base is the longest scale with ``BASE_POSITIONS_PER_SCALE`` * s positions (many
    degrees of freedom: a noise estimate with few would make the far tail of z heavy and
    the false alarms many); up to it the curve is as measured, beyond it extrapolated with
    the slope of a line through the measured octaves (log-log, clipped to [-1, 1]: never falling faster than
    white noise, at most rising as a random walk) and raised to what is measured there
    with at least ``MIN_POSITIONS_PER_SCALE`` * s positions (a noise that rises at long
    scales: tilts, rocking, drift), and at least a white-plus-flicker fit (``gate_flicker``:
    the flicker term only where significant). ``floor`` (octaves, channels; e.g. the
    profile) is a lower bound. Nan where nothing is measured (and no floor)."""
    s = np.asarray(_OCTAVES, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        finite = np.all(np.isfinite(var) & (var > 0), axis=-1)
        # pos falls with the scale: both sets are prefixes
        good = np.cumprod((pos >= BASE_POSITIONS_PER_SCALE * s) & finite, axis=-1).astype(bool)
        meas = np.cumprod((pos >= MIN_POSITIONS_PER_SCALE * s) & finite, axis=-1).astype(bool)
        b = good.sum(axis=-1) - 1
        bb = np.maximum(b, 0)[..., None, None]
        vb = np.take_along_axis(var, bb, axis=-2)
        # the slope: a line through log var over every measured octave (one octave's
        # slope is too noisy to extrapolate with), weighted by the positions per scale
        lv = np.where(meas[..., None], np.log(np.where(finite[..., None] & (var > 0), var, 1.0)), 0.0)
        w = np.where(meas, pos / s, 0.0)[..., None]
        j = np.arange(len(s), dtype=float)[:, None]
        sw = w.sum(axis=-2)
        jm = (w * j).sum(axis=-2) / np.maximum(sw, 1e-300)
        lm = (w * lv).sum(axis=-2) / np.maximum(sw, 1e-300)
        sjj = (w * (j - jm[..., None, :]) ** 2).sum(axis=-2)
        sjl = (w * (j - jm[..., None, :]) * (lv - lm[..., None, :])).sum(axis=-2)
        nmeas = meas.sum(axis=-1)[..., None]
        slope = np.where(nmeas >= 2, np.clip(sjl / np.maximum(sjj, 1e-300) / math.log(2.0), -1.0, 1.0), -1.0)
        ext = vb * (2.0 ** (np.arange(len(s))[:, None] - bb)) ** slope[..., None, :]
        # and at least white noise plus a flicker floor, N^2/s + F^2, fitted to the measured
        # octaves (weights: positions per scale over the model's variance squared): a bias
        # instability flattens the curve only at scales the data cannot measure yet (on
        # carried counts, whose curve falls faster than white, this is conservative)
        use = meas[..., None] & finite[..., None]
        wr = np.where(use, w / np.where(use, var, 1.0) ** 2, 0.0)
        u = 1.0 / s[:, None]
        vv = np.where(use, var, 0.0)
        Suu, Su, S1 = (wr * u * u).sum(axis=-2), (wr * u).sum(axis=-2), wr.sum(axis=-2)
        Suy, Sy = (wr * u * vv).sum(axis=-2), (wr * vv).sum(axis=-2)
        det = Suu * S1 - Su * Su
        ok_fit = (nmeas >= 3) & (det > 0)
        safe = np.where(ok_fit, det, 1.0)
        F2 = np.where(ok_fit, (Suu * Sy - Su * Suy) / safe, 0.0)
        N2 = np.where(ok_fit, np.clip((S1 * Suy - Su * Sy) / safe, 0.0, None), 0.0)
        # with ``gate_flicker`` (a profile gives the floor) only where the data show it
        # (> FLICKER_Z standard errors: an Allan variance from d degrees of freedom has a
        # relative variance ~2/d, d ~ positions/s); without, the fitted floor is kept (a
        # flicker the data cannot yet reject is assumed: no spurious step from a wander)
        F2 = np.where(F2 > FLICKER_Z * np.sqrt(2.0 * Suu / safe), F2, 0.0) if gate_flicker else np.clip(F2, 0.0, None)
        ext = np.maximum(ext, N2[..., None, :] * u + F2[..., None, :])
        # a scale measured with fewer positions raises the curve only where it is clearly
        # above it (a 16-dof variance is within 0.5-1.7x of the truth 95 % of the time)
        ext = np.where(meas[..., None] & (var > MEASURED_RAISE * ext), var, ext)
        out = np.where(good[..., None], var, ext)
        out = np.where((b >= 0)[..., None, None], out, np.nan)
    if floor is not None:
        out = np.where(np.isfinite(out), np.maximum(out, floor), floor)
    return out


def profile_noise_curve(profile: SensorProfile | None, block_s: float = BLOCK_S,
                        scales: tuple[int, ...] = _OCTAVES) -> np.ndarray | None:
    """The profile's variance of an s-block mean (scales, 6): white (ARW, VRW) plus the
    bias instability's flicker floor (the profiles store the Allan-deviation floor itself,
    docs/guide/characterize.md); None without a profile."""
    if profile is None:
        return None
    s = np.asarray(scales, dtype=float)[:, None] * block_s
    g = profile.gyro_arw_rad_sqrt_s**2 / s + profile.gyro_bias_instability_rad_s**2
    a = profile.accel_vrw_mps_sqrt_s**2 / s + (profile.accel_bias_instability_ug * MPS2_PER_UG) ** 2
    return np.hstack([np.repeat(g, 3, axis=1), np.repeat(a, 3, axis=1)])


class BiasStepDetector:
    """Streaming bias-step detector (module docstring). Feed it the samples of a base
    that is not moving (``update``); ``reset`` after motion or a restart. Each alarm is
    returned once; the detector then starts over from the step (the data before it has
    the old bias)."""

    def __init__(self, rate_hz: float, profile: SensorProfile | None = None, *,
                 block_s: float = BLOCK_S, z_threshold: float = Z_THRESHOLD,
                 scales_blocks: tuple[int, ...] = SCALES_BLOCKS, ref_ratio: int = REF_RATIO,
                 max_history_blocks: int = MAX_HISTORY_BLOCKS) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive finite number, not {rate_hz!r}")
        if not (math.isfinite(z_threshold) and z_threshold > 0):
            raise ValueError(f"z_threshold must be a positive finite number, not {z_threshold!r}")
        if not scales_blocks or any(int(s) < 2 or int(s) & (int(s) - 1) for s in scales_blocks):
            raise ValueError(f"scales_blocks must be powers of two >= 2, not {scales_blocks!r}")
        if max(scales_blocks) * ref_ratio > _OCTAVES[-1]:
            raise ValueError(f"the longest reference ({max(scales_blocks)} x {ref_ratio} blocks) exceeds "
                             f"{_OCTAVES[-1]} blocks")
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.block_s = float(block_s)
        self.block_n = max(1, int(round(block_s * rate_hz)))
        self.z_threshold = float(z_threshold)
        self.scales = tuple(int(s) for s in scales_blocks)
        self.ref_ratio = int(ref_ratio)
        self.max_history = max(int(max_history_blocks), 2 * self.ref_ratio * max(self.scales))
        self.floor = profile_noise_curve(profile, self.block_n * self.dt_s)
        self.steps: list[BiasStep] = []  # every step flagged since construction
        self.tilts = 0  # raw alarms explained by a rotation the gyros saw
        #: the largest threshold any test would have alarmed at so far (the benchmark's
        #: calibration: kept only with ``track_level``, it costs the full test every block)
        self.max_level = 0.0
        self.track_level = False
        self._L = np.asarray(self.scales)
        self.reset()

    # ------------------------------------------------------------------ feeding
    def reset(self) -> None:
        """Forget the history (after motion, a restart, or a flagged step)."""
        self._acc = np.zeros(9)  # sums over the open block: gyro (3), accel (3), rotation (3)
        self._acc_n = 0
        self._t_last = math.nan
        cap = self.max_history + 1
        self._x = np.zeros((cap, 6))  # block means: gyro rad/s, accel m/s^2 (body)
        self._phi = np.zeros((cap, 3))  # net rotation at each block's end since the first, rad
        self._t = np.zeros(cap)  # block end times, s
        self._cs = np.zeros((cap + 1, 6))
        self._q = np.zeros((cap + 1, len(_OCTAVES), 6))  # cumulative squared Allan differences
        self._n = 0
        self._ref_lo = 0  # first block a reference may use (after a flagged step: the step)
        self._q_n = 0  # blocks whose Allan differences are in _q
        self._t0 = math.nan  # data time of the history's first block start
        self._curve_keys: np.ndarray | None = None
        self._curve_cache = np.empty(0)
        # the scales, references and noise keys of the cached test
        self._test_shape: tuple[object, ...] | None = None
        self._test_cache: tuple[np.ndarray, ...] = ()
        self._L = np.asarray(self.scales)

    def update(self, block: ImuBlock) -> list[BiasStep]:
        """Take samples (invalid ones skipped); returns the steps flagged in them."""
        if len(block) == 0:
            return []
        g, a, t = block.gyro_rad_s, block.accel_mps2, block.t_s
        # the usual case (every sample valid and finite) without copies: this runs on every
        # window the daemon judges
        sums = g.sum() + a.sum() + t.sum()
        if not (block.valid.all() and math.isfinite(float(sums))):
            ok = block.valid & np.isfinite(g).all(axis=1) & np.isfinite(a).all(axis=1) & np.isfinite(t)
            g, a, t = g[ok], a[ok], t[ok]
        found: list[BiasStep] = []
        i, n = 0, len(t)
        ones = np.ones(min(n, self.block_n))
        while i < n:
            take = min(n - i, self.block_n - self._acc_n)
            sl = slice(i, i + take)
            w = ones[:take]
            self._acc[0:3] += w @ g[sl]
            self._acc[3:6] += w @ a[sl]
            self._acc_n += take
            self._t_last = float(t[i + take - 1])
            i += take
            if self._acc_n == self.block_n:
                m = self._acc[0:6] / self.block_n
                step = self.add_block_means(self._t_last, m[0:3], m[3:6])
                self._acc[:] = 0.0
                self._acc_n = 0
                if step is not None:
                    found.append(step)
        return found

    def add_block_means(self, t_end_s: float, gyro_rad_s: np.ndarray, accel_mps2: np.ndarray) -> BiasStep | None:
        """One block's mean rate (rad/s) and specific force (m/s^2), body FRD, ending at
        data time ``t_end_s``; returns a flagged step or None. (``update`` forms the blocks;
        this entry is also what the benchmark's block-level Monte Carlo drives.)"""
        if self._n == self.max_history:
            self._drop(self.max_history // 2)
        k = self._n
        if k == 0:
            self._t0 = float(t_end_s) - self.block_n * self.dt_s
        self._x[k, 0:3] = gyro_rad_s
        self._x[k, 3:6] = accel_mps2
        self._phi[k] = (self._phi[k - 1] if k else 0.0) + np.asarray(gyro_rad_s) * (self.block_n * self.dt_s)
        self._t[k] = float(t_end_s)
        self._cs[k + 1] = self._cs[k] + self._x[k]
        self._n = k + 1
        if self._n % TEST_EVERY_BLOCKS and not self.track_level:
            return None
        return self._test()

    def _extend_q(self) -> None:
        """Bring the cumulative squared Allan differences up to the blocks held (in one
        vectorised pass: the curves are read every ``NOISE_EVERY_BLOCKS``)."""
        lo, n = self._q_n, self._n
        if n <= lo:
            return
        cs, q = self._cs, self._q
        p = np.arange(lo, n)[None, :]  # new positions (index of a span's last block)
        sc = _OCT[:, None]
        valid = p >= 2 * sc - 1
        i1 = p + 1
        d = (cs[i1] - 2.0 * cs[np.where(valid, i1 - sc, 0)] + cs[np.where(valid, i1 - 2 * sc, 0)]) / sc[..., None]
        d2 = np.where(valid[..., None], d * d, 0.0)  # (octaves, new, 6)
        q[lo + 1:n + 1] = q[lo][None] + np.cumsum(d2, axis=1).transpose(1, 0, 2)
        self._q_n = n

    def _drop(self, keep: int) -> None:
        """Keep the newest ``keep`` blocks."""
        n = self._n
        lo = n - keep
        self._x[:keep] = self._x[lo:n]
        self._phi[:keep] = self._phi[lo:n] - (self._phi[lo - 1] if lo else 0.0)
        self._t0 = float(self._t[lo - 1]) if lo else self._t0
        self._t[:keep] = self._t[lo:n]
        self._cs[0] = 0.0
        np.cumsum(self._x[:keep], axis=0, out=self._cs[1:keep + 1])
        self._q[:keep + 1] = 0.0
        self._q_n = 0
        self._n = keep
        self._extend_q()
        self._ref_lo = max(0, self._ref_lo - lo)
        self._curve_keys, self._test_shape = None, None

    # ------------------------------------------------------------------ the test
    def _curves_at(self, keys: np.ndarray) -> np.ndarray:
        """Noise curves (len(keys), octaves, 6) from blocks [0, key) for each key (at or
        before a test segment's start, moving every ``NOISE_EVERY_BLOCKS``: the curves move
        slowly and are always from data before the segment), cached until the keys move."""
        if self._curve_keys is not None and np.array_equal(keys, self._curve_keys):
            return self._curve_cache
        self._extend_q()
        pos = np.maximum(keys[:, None] - 2 * _OCT[None, :] + 1, 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            var = np.where((pos > 0)[..., None], 0.5 * self._q[keys] / np.maximum(pos, 1)[..., None], np.nan)
        self._curve_cache = noise_curve(var, pos, self.floor, gate_flicker=self.floor is not None)
        self._curve_keys = keys
        return self._curve_cache

    def _test(self) -> BiasStep | None:
        n = self._n
        n16 = n - n % NOISE_EVERY_BLOCKS  # the noise from blocks [0, n16 - L): all move together
        act = []
        for L in self.scales:
            a = n - L  # first block of the test segment
            key = n16 - L
            if key < MIN_HISTORY_BLOCKS:
                break  # the longer scales start later still
            # the noise must be measured up to L / MEASURED_SCALE_RATIO (a far extrapolation
            # underestimates a noise that rises at long scales: tilts, rocking, drift)
            s_meas = L // MEASURED_SCALE_RATIO
            if key - 2 * s_meas + 1 < MIN_POSITIONS_PER_SCALE * s_meas:
                break
            r = min(self.ref_ratio * L, a - self._ref_lo)
            if r < L:
                continue
            act.append((L, a, 1 << (r.bit_length() - 1), key))  # r an octave: its noise is on the curve
        if not act:
            return None
        shape = tuple((L, r, key) for L, _, r, key in act)
        if shape == self._test_shape:
            Ls, Rs, keys, curves, thr = self._test_cache
        else:
            Ls, Rs, keys = (np.array(v) for v in zip(*shape))
            curves = self._curves_at(keys)
            rows = np.arange(len(Ls))
            with np.errstate(invalid="ignore"):
                thr = self.z_threshold * np.sqrt(curves[rows, np.log2(Ls).astype(int)]
                                                 + curves[rows, np.log2(Rs).astype(int)])
            thr = np.where(np.isfinite(thr) & (thr > 0), thr, np.inf)  # no noise known: no test
            self._test_shape, self._test_cache = shape, (Ls, Rs, keys, curves, thr)
        As = n - Ls
        cs = self._cs
        # the cheap part first: the z of every segment; the rest only where one is large
        # (or when the benchmark tracks the largest level)
        ca = cs[As]
        d = (cs[n] - ca) / Ls[:, None] - (ca - cs[As - Rs]) / Rs[:, None]
        if not ((np.abs(d) >= thr).any() or self.track_level):
            return None
        z, ok = self._z(cs, curves, As, n, Ls, Rs)
        if not ok.any():
            return None
        zz = np.where(ok, np.abs(z), 0.0)
        i, ch = np.unravel_index(int(np.argmax(zz)), zz.shape)
        return self._confirm(int(Ls[i]), int(Rs[i]), int(ch), float(z[i, ch]), curves[i])

    def _z(self, cs: np.ndarray, curves: np.ndarray, a: np.ndarray, n: int, L: np.ndarray, r: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
        """z (len(L), 6) of each test segment [a, n) against its reference [a - r, a), per
        channel, and which alarm (|z| at the threshold, both halves agreeing; channels with
        an unknown noise never)."""
        h = L // 2
        rows = np.arange(len(L))
        lg = np.log2(L).astype(int)
        v_L, v_h = curves[rows, lg], curves[rows, lg - 1]
        v_r = curves[rows, np.log2(r).astype(int)]
        m_ref = (cs[a] - cs[a - r]) / r[:, None]
        hr = r // 2
        v_hr = curves[rows, np.log2(hr).astype(int)]
        with np.errstate(invalid="ignore"):
            # the reference must be one level: its halves agree to within the threshold (a
            # knock or a tilt in it would move every test segment after it by its share of
            # the mean; a step just before the test segment, not yet flagged, moves them less)
            z_ref = ((cs[a] - cs[a - hr]) - (cs[a - hr] - cs[a - r])) / hr[:, None] / np.sqrt(2.0 * v_hr)
            z = ((cs[n] - cs[a]) / L[:, None] - m_ref) / np.sqrt(v_L + v_r)
            s_h = np.sqrt(v_h + v_r)
            sg = np.sign(z)
            z1 = ((cs[a + h] - cs[a]) / h[:, None] - m_ref) / s_h * sg
            z2 = ((cs[n] - cs[a + h]) / h[:, None] - m_ref) / s_h * sg
            half = 0.5 * self.z_threshold
            ok = ((np.abs(z) >= self.z_threshold) & np.isfinite(z) & (v_L + v_r > 0)
                  & (z1 >= half) & (z2 >= half) & (np.abs(z_ref) < self.z_threshold))
            gyro_ok = (L >= MIN_GYRO_SCALE_BLOCKS)[:, None]
            ok[:, 0:3] &= gyro_ok
            # the threshold at which this evaluation would alarm (the benchmark's calibration)
            level = np.minimum(np.abs(z), 2.0 * np.minimum(z1, z2))
            level = np.where(level > np.abs(z_ref), level, 0.0)
            level[:, 0:3] = np.where(gyro_ok, level[:, 0:3], 0.0)
            top = float(np.nanmax(level, initial=0.0))
            if top > self.max_level:
                self.max_level = top
        return z, ok

    def _confirm(self, L: int, r: int, ch: int, z0: float, curve: np.ndarray) -> BiasStep | None:
        """A raw alarm on channel ``ch`` at scale L against a reference of r blocks: is it
        a rotation of the base the gyros saw (module docstring), or a bias step? A step is
        flagged and logged, its time and size refined, and the history restarted from it."""
        n = self._n
        a = n - L
        lo = a - r
        x = self._x[lo:n]
        tau = self.block_n * self.dt_s
        # the median rate of the history's blocks (Earth rate and bias: no rotation of the
        # base; a short reference's mean would carry the base's net rocking over it, a mean
        # the rotation being judged)
        w_ref = np.median(self._x[:n, 0:3], axis=0)
        # rotation of the base at each block's middle since the reference's start
        phi = self._phi[lo:n] - (self._phi[lo - 1] if lo else 0.0) - x[:, 0:3] * (0.5 * tau)
        phi -= np.outer(np.arange(n - lo) * tau + 0.5 * tau, w_ref)
        dphi = phi[r:].mean(axis=0) - phi[:r].mean(axis=0)
        ref, test = x[:r].mean(axis=0), x[r:].mean(axis=0)
        d_raw = test - ref
        # what that rotation does to constant vectors in the body: v' = v - dphi x v
        d_pred = np.concatenate([-np.cross(dphi, ref[0:3]), -np.cross(dphi, ref[3:6])])
        res = d_raw - d_pred
        sig = np.sqrt(curve[int(math.log2(L))] + curve[int(math.log2(r))])
        sensor = "gyro" if ch < 3 else "accel"
        acc_pred = float(np.linalg.norm(d_pred[3:]))
        rotation_seen = (acc_pred >= self.z_threshold * float(np.linalg.norm(sig[3:]))
                         and float(np.linalg.norm(res[3:])) <= TILT_RESIDUAL_FRACTION * acc_pred)
        if ch < 3:
            # a gyro alarm with a rotation the accelerometers confirm (gravity moved as the
            # gyros say) is the base rotating, not a gyro bias (which moves no gravity)
            explained = rotation_seen or abs(res[ch]) < self.z_threshold * sig[ch]
        else:
            explained = (abs(res[ch]) < self.z_threshold * sig[ch]
                         or abs(res[ch]) <= TILT_RESIDUAL_FRACTION * acc_pred)
        if explained:
            self.tilts += 1
            log.info("the %s %s mean changed by %.1f sigma near t = %.1f s with a rotation of %.3g deg the gyros "
                     "saw: the base tilted, not a bias step", sensor, _AXES[ch % 3], abs(z0), self._t[a - 1],
                     math.degrees(float(np.linalg.norm(dphi))), extra={"event": "tilt_not_bias_step"})
            return None
        # the change time: the split of [lo, n) with the largest two-segment statistic
        # (the post-step part at least L/4 blocks), and the size at that split
        c = np.concatenate([[0.0], np.cumsum(x[:, ch])])
        m = n - lo
        k = np.arange(max(1, m - 2 * L), m - max(1, L // 4) + 1)
        d = (c[m] - c[k]) / (m - k) - (c[k] - c[0]) / k
        j = int(np.argmax(d * d / (1.0 / k + 1.0 / (m - k))))
        kk = int(k[j])
        size = float(d[j]) / (RAD_S_PER_DPH if ch < 3 else MPS2_PER_UG)
        step = BiasStep(sensor, _AXES[ch % 3], size, "deg/h" if ch < 3 else "ug", float(res[ch] / sig[ch]),
                        float(self._t[lo + kk - 1]), float(self._t[n - 1]), L * tau)
        self.steps.append(step)
        log.warning("sensor fault: %s", step.describe(), extra={"event": "bias_step", **step.as_dict()})
        # references start at the step from now on: the blocks before it have the old
        # bias (the noise curve keeps them: a step is one event in a differencing statistic)
        self._ref_lo = lo + kk
        return step

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        """For the daemon's status: steps flagged, the last one, tilts explained."""
        last = self.steps[-1] if self.steps else None
        return {"flagged": len(self.steps), "last": None if last is None else last.as_dict(),
                "last_text": None if last is None else last.describe(), "tilts_not_steps": self.tilts}
