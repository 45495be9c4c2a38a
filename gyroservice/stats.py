"""Running moments of vector channels, merged block by block (Chan et al.'s parallel
update). Memory is O(1) in the number of samples; blocks of any size can be added."""

from __future__ import annotations

import numpy as np


class RunningMoments:
    """Mean and variance of an (n, k) sample stream, per channel."""

    def __init__(self, channels: int) -> None:
        self.k = channels
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.mean = np.zeros(self.k)
        self.m2 = np.zeros(self.k)

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float).reshape(-1, self.k)
        nb = x.shape[0]
        if nb == 0:
            return
        xt = np.ascontiguousarray(x.T)  # channel-major: contiguous reductions, ~2x faster
        mb = xt.mean(axis=1)
        d = xt - mb[:, None]
        m2b = np.einsum("ij,ij->i", d, d)
        n = self.n + nb
        delta = mb - self.mean
        self.mean = self.mean + delta * (nb / n)
        self.m2 = self.m2 + m2b + delta**2 * (self.n * nb / n)
        self.n = n

    def merge(self, other: RunningMoments) -> None:
        if other.n == 0:
            return
        n = self.n + other.n
        delta = other.mean - self.mean
        self.mean = self.mean + delta * (other.n / n)
        self.m2 = self.m2 + other.m2 + delta**2 * (self.n * other.n / n)
        self.n = n

    @property
    def var(self) -> np.ndarray:
        """Sample variance per channel (ddof=1); zeros until two samples are in."""
        return self.m2 / (self.n - 1) if self.n > 1 else np.zeros(self.k)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)


class BlockReservoir:
    """Sums of an (n, k) stream over consecutive blocks of ``block_n`` samples, kept in a
    bounded reservoir: when ``max_blocks`` blocks are full, neighbouring pairs merge and the
    block length doubles, so memory is O(max_blocks) at any run time while the blocks stay
    short enough (1 h at the defaults: blocks of 3.2 s) for outlier rejection and batch means.

    ``add(x, extra)`` takes the samples and an optional per-sample addend (the coning term of
    :class:`~gyroservice.aligners.base.MeanAccumulator`) summed into the same blocks."""

    def __init__(self, channels: int, block_n: int, max_blocks: int = 2048) -> None:
        if block_n < 1 or max_blocks < 4 or max_blocks % 2:
            raise ValueError("BlockReservoir: block_n >= 1 and an even max_blocks >= 4")
        self.k = channels
        self.block_n = int(block_n)
        self.max_blocks = int(max_blocks)
        self.sums = np.zeros((max_blocks, channels))
        self.counts = np.zeros(max_blocks)
        self.t_sums = np.zeros(max_blocks)  # sum of sample times, for the blocks' mean times
        self.full = 0  # number of closed blocks
        self.merges = 0

    @property
    def partial_n(self) -> int:
        return int(self.counts[self.full]) if self.full < self.max_blocks else 0

    def add(self, x: np.ndarray, t: np.ndarray) -> None:
        """Samples ``x`` (n, k) at times ``t`` (n,), in time order."""
        i, n = 0, x.shape[0]
        while i < n:
            room = self.block_n - int(self.counts[self.full])
            if room == self.block_n and n - i >= 2 * self.block_n:
                # whole blocks at once (vectorised); no more than fit before a merge
                nb = min((n - i) // self.block_n, self.max_blocks - self.full - 1)
                if nb > 0:
                    j = i + nb * self.block_n
                    sl = slice(self.full, self.full + nb)
                    self.sums[sl] = x[i:j].reshape(nb, self.block_n, self.k).sum(axis=1)
                    self.t_sums[sl] = t[i:j].reshape(nb, self.block_n).sum(axis=1)
                    self.counts[sl] = self.block_n
                    self.full += nb
                    i = j
                    continue
            take = min(room, n - i)
            self.sums[self.full] += x[i : i + take].sum(axis=0)
            self.t_sums[self.full] += t[i : i + take].sum()
            self.counts[self.full] += take
            i += take
            if self.counts[self.full] >= self.block_n:
                self.full += 1
                if self.full == self.max_blocks:
                    self._merge()

    def _merge(self) -> None:
        h = self.max_blocks // 2
        for a in (self.sums, self.counts, self.t_sums):
            a[:h] = a[0::2] + a[1::2]
            a[h:] = 0.0
        self.full = h
        self.block_n *= 2
        self.merges += 1

    def blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closed blocks then the open one (if it holds samples): means (m, k), counts (m,),
        mean times (m,)."""
        m = self.full + (1 if self.partial_n > 0 else 0)
        c = self.counts[:m]
        return self.sums[:m] / c[:, None], c.copy(), self.t_sums[:m] / c

    def copy(self) -> BlockReservoir:
        other = BlockReservoir.__new__(BlockReservoir)
        other.__dict__.update(self.__dict__)
        for name in ("sums", "counts", "t_sums"):
            setattr(other, name, getattr(self, name).copy())
        return other


#: Outlier threshold of the block test, in robust standard deviations (MAD * 1.4826). Gaussian
#: noise exceeds 6 in one of six channels of one block about once in 10^8 blocks.
OUTLIER_Z = 6.0


def line_fit(t: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Weighted least-squares y = a + b (t - tc) per channel: (a, b, tc, sum w (t - tc)^2)."""
    tc = float(np.sum(w * t) / np.sum(w))
    dt = t - tc
    sxx = float(np.sum(w * dt * dt))
    a = (w[:, None] * y).sum(axis=0) / np.sum(w)
    b = (w * dt) @ (y - a) / sxx if sxx > 0 else np.zeros(y.shape[1])
    return a, b, tc, sxx


def reject_outlier_blocks(
    y: np.ndarray, c: np.ndarray, t: np.ndarray, floor: np.ndarray, z: float = OUTLIER_Z
) -> np.ndarray:
    """Which blocks to keep: a block is an outlier when any channel's mean lies more than ``z``
    robust standard deviations (MAD of the residuals about a straight-line fit, scaled to the
    block's sample count) from the fit of the kept blocks. ``floor`` (per channel) is the
    smallest spread believed (noise-free data). Iterated to a fixed point (a few passes)."""
    keep = np.ones(len(c), dtype=bool)
    if len(c) < 8:
        return keep
    sw = np.sqrt(c / np.median(c))
    for _ in range(5):
        a, b, tc, _ = line_fit(t[keep], y[keep], c[keep])
        r = (y - a - np.outer(t - tc, b)) * sw[:, None]
        rk = r[keep]
        scale = 1.4826 * np.median(np.abs(rk - np.median(rk, axis=0)), axis=0)
        scale = np.maximum(scale, floor)
        new = np.all(np.abs(r) <= z * scale, axis=1)
        if np.array_equal(new, keep) or new.sum() < len(c) // 2:
            break
        keep = new
    return keep


#: The carried-quantisation term of :func:`dc_variance` is used beyond this many standard errors.
QUANT_Z = 2.0


def dc_variance(e: np.ndarray) -> tuple[np.ndarray, bool]:
    """Variance of one batch mean as the low-frequency (DC) level of the batch means'
    spectrum, per channel, from detrended residuals ``e`` (m, k).

    The periodogram ordinates I_j = |E_j|^2 / m (j = 1 .. (m-1)/2) of white batch means all
    have the batch variance as their mean, so averaging them is the batch-means estimate. A
    delta-angle quantisation whose residual is carried to the next sample adds the
    *difference* of a white sequence, whose spectrum is 4 sin^2(pi j / m) times its level:
    it dominates the per-sample (and short-batch) variance but not the mean. The model
    I_j = A + B 4 sin^2(pi j/m) is fitted (weighted by the model's own variance, one pass)
    and A taken where B is significant (> QUANT_Z standard errors); otherwise the plain average.
    Returns (A per channel, whether the quantisation term was used on any channel)."""
    m, k = e.shape
    E = np.fft.rfft(e, axis=0)
    J = (m - 1) // 2
    I = (np.abs(E[1 : J + 1]) ** 2) / m * (m / max(m - 2, 1))  # noqa: E741 (the periodogram I); two dof spent on the line fit
    s = 4.0 * np.sin(np.pi * np.arange(1, J + 1) / m) ** 2
    A = I.mean(axis=0)
    used = False
    if J < 6:
        return A, used
    X = np.column_stack([np.ones(J), s])
    for ch in range(k):
        if not A[ch] > 0:
            continue
        y = I[:, ch] / A[ch]  # unit level: the weights below stay finite
        coef = np.linalg.lstsq(X, y, rcond=None)[0]
        for _ in range(2):
            model = np.maximum(X @ coef, 1e-3)
            W = 1.0 / model**2
            XtW = X.T * W
            cov = np.linalg.inv(XtW @ X)
            coef = cov @ (XtW @ y)
        # the periodogram ordinates are exponential: var = model^2, so cov is the parameters' covariance
        if coef[1] > QUANT_Z * np.sqrt(cov[1, 1]):
            A[ch] *= max(coef[0], 1e-3)
            used = True
    return A, used


#: A channel is on a value lattice when every finite value is an integer multiple of one step to
#: within this fraction of the step (text files keep ~10 significant digits: 1e-10 relative).
LATTICE_TOL = 0.01
#: ... with at least this many distinct non-zero magnitudes (one proves nothing: a constant
#: channel fits a step of its own value or any fraction of it), and counts no larger than this (continuous
#: data would fit a step at its float spacing, with counts of 1e12 and more)
LATTICE_MIN_LEVELS = 2
LATTICE_MAX_COUNT = 1e6


def value_quantum(x: np.ndarray) -> np.ndarray:
    """The step of the value lattice of each channel of ``x`` (n, k), in the channel's own
    units, or 0 where its values are not on one (continuous data).

    A delta-angle / delta-velocity unit sends integer counts; divided by the sample interval
    they become rates on a lattice of step count / dt. With the rounding remainder carried to
    the next sample, a count step is not noise that accumulates: its integral is bounded by
    one count (the carried-quantisation term of :func:`dc_variance`). A test that reads the
    per-sample spread as vibration or motion must allow for it: the per-sample spread of
    carried quantisation is step / sqrt(6) at most (:func:`carried_quantisation_spread`).

    The step is the smallest spacing between the distinct magnitudes (merged within
    LATTICE_TOL of each other), refined by least squares over all samples, and accepted when
    every value is within LATTICE_TOL of an integer multiple of it."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if x.shape[0] == 1 and x.shape[1] != 1:
        x = x.T
    out = np.zeros(x.shape[1])
    for ch in range(x.shape[1]):
        v = x[:, ch]
        v = v[np.isfinite(v)]
        u = np.unique(np.abs(v[v != 0.0]))
        if len(u) < LATTICE_MIN_LEVELS:
            continue
        # merge magnitudes equal to within the tolerance of the smallest one (printing noise)
        levels = [u[0]]
        for val in u[1:]:
            if val - levels[-1] > 1e-6 * val:
                levels.append(val)
        if len(levels) < LATTICE_MIN_LEVELS:
            continue
        lv = np.array(levels)
        q = float(min(lv[0], np.min(np.diff(lv))))
        if not q > 0 or lv[-1] / q > LATTICE_MAX_COUNT:
            continue
        c = np.round(v / q)
        if np.max(np.abs(v / q - c)) > LATTICE_TOL:
            continue
        nz = c != 0
        q = float(np.sum(v[nz] * c[nz]) / np.sum(c[nz] ** 2))
        if np.max(np.abs(v / q - np.round(v / q))) <= LATTICE_TOL:
            out[ch] = q
    return out


def carried_quantisation_spread(step: np.ndarray | float) -> np.ndarray:
    """The largest per-sample standard deviation that quantisation with the remainder carried
    adds to a channel on a lattice of ``step`` (the output is the true increment plus the
    difference of two residuals, each uniform on one step at most: variance step^2 / 6), in
    the step's units. Below one step of noise the residuals are not uniform and the spread is
    smaller; a count step between two samples is then all a still unit shows."""
    return np.asarray(step, dtype=float) / np.sqrt(6.0)
