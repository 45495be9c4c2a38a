"""Allan-deviation characterisation of a long stationary log (IEEE Std 952 noise terms).

The overlapping Allan deviation of each gyro and accelerometer channel is computed
with ``allantools.oadev`` (rate data, ``data_type="freq"``) on log-spaced averaging
times from one sample to a ninth of the record. The Allan variance is then fitted,
by non-negative weighted least squares, with the sum of the classical terms

    sigma^2(tau) = N^2 / tau  +  F^2  +  K^2 tau / 3

N  angle (velocity) random walk, rad/sqrt(s) (m/s/sqrt(s)): the tau^-1/2 line;
F  the flicker floor of the Allan deviation (the "bias instability" as the sensor
   profiles store it: ``gyro_bias_instability_dph`` is the Allan-deviation floor);
   IEEE 952's B = F / sqrt(2 ln 2 / pi) = F / 0.664 is reported alongside;
K  rate (acceleration) random walk.

Each point is weighted by the statistical error of its estimate (relative error
1/sqrt(n/m), m samples per average), so the few long-tau points of a 1 h log count
for what they are worth; K is kept only when it lowers the fit's chi^2 by more
than 9 (on an hour of a navigation-grade sensor it is not identifiable). Fitting the
whole curve instead of reading one point (sigma at tau = 1 s, the minimum) keeps
ARW unbiased by the floor and the floor unbiased by the white noise.

What the record cannot resolve is not written as zero. A term the fit puts at (or near)
0 has an uncertainty of its own: the 1-sigma of the fitted coefficient (sigma^2 = N^2, F^2),
from the weighted least-squares covariance, inflated by the fit's chi^2 per degree of
freedom when the curve is not the noise model. Each figure reported (and written to a
profile) is the larger of the fit and that resolution limit; ``floor_resolved`` /
``random_walk_resolved`` say which it is. A constant channel (no noise at all) is an error.

A record that is not stationary is warned about (``Characterization.warnings``): an
Allan deviation the noise terms do not explain (a periodic motion, rocking or vibration,
bulges it at a fraction of its period; steps and drifts raise it at long tau), tilt steps
between the accelerometers' 10 s means (beyond the scatter of the others), and a drift
the fit needs the rate-random-walk term for. These are judged against the record's own
scatter, not fixed limits.

Memory: Allan deviation needs the whole series; :func:`load_log` keeps it in memory
(a 1 h log at 100 Hz is 360 000 x 6 float64 = 17 MB; 10 h at 200 Hz is 350 MB).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..constants import G0_MPS2, RAD_PER_DEG

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

DEG = RAD_PER_DEG
G0 = G0_MPS2
FLICKER_B_FACTOR = float(np.sqrt(2 * np.log(2) / np.pi))  # 0.664: ADEV floor = 0.664 B
GYRO_AXES = ("gx", "gy", "gz")
ACCEL_AXES = ("ax", "ay", "az")


@dataclass
class AllanFit:
    """Fitted noise terms of one channel, SI units (rate channel in rad/s or m/s^2)."""

    channel: str
    random_walk: float  # N, unit/sqrt(Hz) = (rad or m/s)/sqrt(s)
    floor: float  # F, unit (rad/s or m/s^2)
    rate_random_walk: float  # K, unit*sqrt(Hz)
    tau_s: np.ndarray = field(repr=False)
    adev: np.ndarray = field(repr=False)
    adev_err: np.ndarray = field(repr=False)
    min_adev: float = 0.0
    tau_min_s: float = 0.0
    #: 1-sigma resolution of N and F from the fit (same units as they): the smallest
    #: figure the record can tell from zero
    random_walk_resolution: float = 0.0
    floor_resolution: float = 0.0
    #: chi^2 per degree of freedom of the fit (about 1 or below for noise the model explains)
    chi2_per_dof: float = 0.0
    #: the averaging time where the Allan deviation exceeds the model most, s, and by how
    #: many of its standard errors
    worst_tau_s: float = 0.0
    worst_excess_sigma: float = 0.0
    #: the smallest step between the channel's values (a quantised output), unit; None: not quantised
    quantum: float | None = None

    @property
    def random_walk_resolved(self) -> bool:
        return self.random_walk > self.random_walk_resolution

    @property
    def floor_resolved(self) -> bool:
        return self.floor > self.floor_resolution

    @property
    def random_walk_reported(self) -> float:
        """N, or the resolution limit where the fit is below it (never 0 for a noisy channel)."""
        return max(self.random_walk, self.random_walk_resolution)

    @property
    def floor_reported(self) -> float:
        """F, or the resolution limit where the fit is below it (never 0 for a noisy channel)."""
        return max(self.floor, self.floor_resolution)

    def model(self, tau: ArrayLike) -> np.ndarray:
        """The fitted Allan deviation at averaging times ``tau`` (s), in the channel's unit."""
        tau = np.asarray(tau, dtype=float)
        return np.sqrt(self.random_walk**2 / tau + self.floor**2 + self.rate_random_walk**2 * tau / 3)


@dataclass
class Characterization:
    rate_hz: float
    duration_s: float
    samples: int
    gyro: list[AllanFit]  # per axis
    accel: list[AllanFit]
    #: why the record does not look stationary (tilt steps, rocking, drift): one line each
    warnings: list[str] = field(default_factory=list)

    # the profile figures: RMS over the three axes of each sensor triad
    @staticmethod
    def _rms(vals: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(vals))))

    @property
    def gyro_arw_dpsh(self) -> float:
        return self._rms([f.random_walk_reported for f in self.gyro]) / DEG * 60.0

    @property
    def gyro_bias_instability_dph(self) -> float:
        return self._rms([f.floor_reported for f in self.gyro]) / DEG * 3600.0

    @property
    def gyro_rrw_dph_sqrt_h(self) -> float:
        return self._rms([f.rate_random_walk for f in self.gyro]) / DEG * 3600.0 * 60.0

    @property
    def accel_vrw_mpsph(self) -> float:
        return self._rms([f.random_walk_reported for f in self.accel]) * 60.0

    @property
    def accel_bias_instability_ug(self) -> float:
        return self._rms([f.floor_reported for f in self.accel]) / G0 * 1e6

    @property
    def unresolved(self) -> list[str]:
        """The figures written as their resolution limit (``"ax floor"``, ...)."""
        return [
            f"{f.channel} {what}"
            for f in self.gyro + self.accel
            for what, ok in (("random walk", f.random_walk_resolved), ("floor", f.floor_resolved))
            if not ok
        ]

    def to_json_dict(self) -> dict[str, Any]:
        def ch(f: AllanFit, rw_unit: str, rw_scale: float, fl_unit: str, fl_scale: float) -> dict[str, Any]:
            return {
                "channel": f.channel,
                f"random_walk_{rw_unit}": f.random_walk_reported * rw_scale,
                f"random_walk_fit_{rw_unit}": f.random_walk * rw_scale,
                f"random_walk_resolution_{rw_unit}": f.random_walk_resolution * rw_scale,
                "random_walk_resolved": f.random_walk_resolved,
                f"floor_{fl_unit}": f.floor_reported * fl_scale,
                f"floor_fit_{fl_unit}": f.floor * fl_scale,
                f"floor_resolution_{fl_unit}": f.floor_resolution * fl_scale,
                "floor_resolved": f.floor_resolved,
                f"ieee952_B_{fl_unit}": f.floor_reported * fl_scale / FLICKER_B_FACTOR,
                f"min_adev_{fl_unit}": f.min_adev * fl_scale,
                "tau_at_min_s": f.tau_min_s,
                "rate_random_walk_si": f.rate_random_walk,
                "fit_chi2_per_dof": f.chi2_per_dof,
                "worst_tau_s": f.worst_tau_s,
                "worst_excess_sigma": f.worst_excess_sigma,
                f"quantum_{fl_unit}": None if f.quantum is None else f.quantum * fl_scale,
                "tau_s": f.tau_s.tolist(),
                "adev_si": f.adev.tolist(),
            }

        return {
            "rate_hz": self.rate_hz,
            "duration_s": self.duration_s,
            "samples": self.samples,
            "gyro_arw_dpsh": self.gyro_arw_dpsh,
            "gyro_bias_instability_dph": self.gyro_bias_instability_dph,
            "gyro_bias_instability_ieee952_B_dph": self.gyro_bias_instability_dph / FLICKER_B_FACTOR,
            "gyro_rate_random_walk_dph_sqrt_h": self.gyro_rrw_dph_sqrt_h,
            "accel_vrw_mpsph": self.accel_vrw_mpsph,
            "accel_bias_instability_ug": self.accel_bias_instability_ug,
            "gyro": [ch(f, "dpsh", 60.0 / DEG, "dph", 3600.0 / DEG) for f in self.gyro],
            "accel": [ch(f, "mpsph", 60.0, "ug", 1e6 / G0) for f in self.accel],
            "written_as_resolution_limit": self.unresolved,
            "warnings": list(self.warnings),
        }


def load_log(
    path: str | Path, rate_hz: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """Read a CSV log (contract ``t,gx,gy,gz,ax,ay,az``) fully into memory.

    Returns (t, gyro (n,3), accel (n,3), rate_hz, gaps) where ``gaps`` counts sample
    intervals longer than 1.5 nominal (Allan deviation assumes uniform sampling)."""
    from ..io_csv import read_csv_blocks

    ts, gs, as_ = [], [], []
    for b in read_csv_blocks(path, chunk_rows=50_000):
        ts.append(b.t_s)
        gs.append(b.gyro_rad_s)
        as_.append(b.accel_mps2)
    if not ts:
        return np.empty(0), np.empty((0, 3)), np.empty((0, 3)), float(rate_hz or 0.0), 0
    t = np.concatenate(ts)
    g = np.concatenate(gs)
    a = np.concatenate(as_)
    dt = np.diff(t)
    if rate_hz is None:
        if len(dt) == 0:
            raise ValueError("too few samples to estimate the rate; give --rate")
        rate_hz = 1.0 / float(np.median(dt))
    gaps = int(np.sum(dt > 1.5 / rate_hz))
    return t, g, a, float(rate_hz), gaps


def log_taus(n: int, rate_hz: float, per_decade: int = 10) -> np.ndarray:
    """Averaging times from one sample to a ninth of the record, log-spaced (integer multiples of dt)."""
    m_max = max(1, n // 9)
    m = np.unique(
        np.round(np.logspace(0, np.log10(m_max), max(2, int(np.log10(m_max) * per_decade) + 1))).astype(int)
    )
    return m / rate_hz


#: chi^2 per degree of freedom above which the Allan deviation is "not the noise model":
#: the error bars used are conservative (independent averages only), so noise the model
#: explains stays near or below 1 (<= 1.3 on 12 simulated still records, quantised or not);
#: 25 is a typical point 5 standard errors off
MISFIT_CHI2_PER_DOF = 25.0
#: a step between consecutive 10 s accelerometer means this many robust sigmas of the
#: others (and at least TILT_STEP_MIN_RAD) is a tilt step
TILT_STEP_Z = 8.0
TILT_STEP_MIN_RAD = 2e-5  # 4 arcsec, 20 ug
TILT_BLOCK_S = 10.0


def channel_quantum(x: np.ndarray) -> float | None:
    """The output step of a quantised channel (integer counts times a quantum; with the
    remainder carried the rate samples still take only multiples of it), or None when the
    values are not on a grid (fewer distinct values than a quarter of the samples, and
    every distinct value a multiple of the smallest step to 1e-6 of it)."""
    x = np.asarray(x, dtype=float)
    u = np.unique(x)
    if len(u) < 2 or len(u) > len(x) // 4:
        return None
    q = float(np.min(np.diff(u)))
    if q <= 0:
        return None
    k = (u - u[0]) / q
    return q if bool(np.all(np.abs(k - np.round(k)) < 1e-6 * np.maximum(1.0, np.abs(k)))) else None


def allan_fit(x: np.ndarray, rate_hz: float, channel: str = "") -> AllanFit:
    """Overlapping Allan deviation of one rate channel and the NNLS fit of N, F, K, with
    the resolution of N and F and the quality of the fit (docstring of the module)."""
    import allantools
    from scipy.optimize import nnls

    x = np.asarray(x, dtype=float)
    name = channel or "the channel"
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: NaN or infinite values")
    if len(x) and float(np.ptp(x)) == 0.0:
        raise ValueError(
            f"{name} is constant over the record ({x[0]:g}): no noise to characterise "
            "(a dead channel or a log that is not a sensor's output)"
        )
    quantum = channel_quantum(x)
    x = x - x.mean()  # the constant part (Earth rate, gravity, bias) has zero Allan variance anyway
    tau, ad, ade, ns = allantools.oadev(x, rate=rate_hz, data_type="freq", taus=log_taus(len(x), rate_hz))
    ok = (ad > 0) & np.isfinite(ad) & (ns > 1)
    tau, ad, ade = tau[ok], ad[ok], ade[ok]
    if len(tau) < 3:
        raise ValueError("record too short for an Allan deviation (need at least ~30 samples)")
    # weights: the error of sigma^2 is ~ 2 sigma^2 / sqrt(edf), edf ~ n / m (the number of
    # independent averages; allantools' ade counts the overlapping ones and is too optimistic)
    m = tau * rate_hz
    err = ad / np.sqrt(np.maximum(len(x) / m, 1.0))
    w = 1.0 / (2.0 * ad * err)
    A = np.column_stack([1.0 / tau, np.ones_like(tau), tau / 3.0, 3.0 / tau**2])
    # columns: N^2, F^2, K^2 and, for a quantised channel only, the quantisation noise of
    # its integrated output (IEEE 952: 3 Q^2 / tau^2, Q the angle or velocity quantum; with
    # the remainder carried it does not accumulate, and it is not white rate noise)
    cols = [0, 1] + ([3] if quantum is not None else [])

    def fit(use: list[int]) -> tuple[np.ndarray, float]:
        ci, ri = nnls(A[:, use] * w[:, None], ad**2 * w)
        full = np.zeros(4)
        full[use] = ci
        return full, float(ri)

    c2, r2 = fit(cols)
    c3, r3 = fit(cols + [2])
    # the rate-random-walk term only when the data demand it (chi^2 drop > 9): on an hour of
    # a navigation-grade sensor it is not identifiable and would eat the floor
    use_k = r2**2 - r3**2 > 9.0
    use = cols + [2] if use_k else cols
    c = c3 if use_k else c2
    dof = max(len(tau) - len(use), 1)
    chi2_dof = float((r3 if use_k else r2) ** 2 / dof)
    # covariance of the coefficients (N^2, F^2, ...) of the weighted fit, inflated by the
    # misfit: its diagonal is what the record can resolve of each
    Aw = A[:, use] * w[:, None]
    cov = np.linalg.pinv(Aw.T @ Aw) * max(1.0, chi2_dof)
    res = np.sqrt(np.maximum(np.diag(cov)[:2], 0.0))  # N^2 and F^2 come first in ``use``
    model = np.sqrt(A @ c)
    z = (ad - model) / err
    j = int(np.argmax(z))
    k = int(np.argmin(ad))
    return AllanFit(
        channel,
        float(np.sqrt(c[0])),
        float(np.sqrt(c[1])),
        float(np.sqrt(c[2])),
        tau,
        ad,
        ade,
        float(ad[k]),
        float(tau[k]),
        random_walk_resolution=float(np.sqrt(res[0])),
        floor_resolution=float(np.sqrt(res[1])),
        chi2_per_dof=chi2_dof,
        worst_tau_s=float(tau[j]),
        worst_excess_sigma=float(z[j]),
        quantum=quantum,
    )


def tilt_steps(accel: np.ndarray, rate_hz: float) -> list[tuple[float, float]]:
    """Tilt steps: ``(t_s, step_rad)`` where the horizontal part of the accelerometers' 10 s
    means differs across one block (mean k+1 minus mean k-1: a step inside block k is seen
    whole) by more than TILT_STEP_Z robust sigmas of all such differences (and at least
    TILT_STEP_MIN_RAD); the record's own scatter is the yardstick. Neighbouring hits are
    one step."""
    b = int(round(TILT_BLOCK_S * rate_hz))
    nb = len(accel) // max(b, 1)
    if b < 1 or nb < 8:
        return []
    am = accel[: nb * b].reshape(nb, b, 3).mean(axis=1)
    g = float(np.linalg.norm(am.mean(axis=0)))
    if not g > 0:
        return []
    u = am.mean(axis=0) / g
    tilt = (am - np.outer(am @ u, u)) / g  # rad, the horizontal part about the mean vertical
    d = tilt[2:] - tilt[:-2]
    mag = np.linalg.norm(d, axis=1)
    robust = float(np.sqrt(np.sum((1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0)) ** 2)))
    lim = max(TILT_STEP_Z * robust, TILT_STEP_MIN_RAD)
    hits = np.flatnonzero(mag > lim)
    steps: list[tuple[float, float]] = []
    for run in np.split(hits, np.flatnonzero(np.diff(hits) > 1) + 1) if len(hits) else []:
        k = int(run[np.argmax(mag[run])])
        steps.append(((k + 1.5) * TILT_BLOCK_S, float(mag[k])))  # d[k] spans blocks k .. k+2
    return steps


def stationarity_warnings(ch: Characterization, accel: np.ndarray) -> list[str]:
    """What says the record is not a stationary sensor's noise: tilt steps, an Allan
    deviation the noise model does not explain (rocking, vibration, steps), a drift."""
    out = []
    steps = tilt_steps(accel, ch.rate_hz)
    if steps:
        big = sorted(steps, key=lambda s: -s[1])[:3]
        out.append(
            f"{len(steps)} tilt step(s) between 10 s accelerometer means, up to "
            f"{np.degrees(big[0][1]):.3f} deg (at t = "
            + ", ".join(f"{t:.0f}" for t, _ in big)
            + " s): the unit was moved or its base settled; the floors are the base's, not the sensor's"
        )
    for f in ch.gyro + ch.accel:
        if f.chi2_per_dof > MISFIT_CHI2_PER_DOF:
            where = (
                "a periodic motion (rocking, vibration) or steps"
                if f.worst_tau_s < 10.0
                else "a drift, steps or a slow motion"
            )
            out.append(
                f"{f.channel}: the Allan deviation is not sensor noise (chi^2/dof {f.chi2_per_dof:.0f} "
                f"against the N/F/K model; {f.worst_excess_sigma:.0f} standard errors above it at tau "
                f"{f.worst_tau_s:.3g} s): {where}; its figures are upper bounds"
            )
        elif f.rate_random_walk > 0:
            out.append(f"{f.channel}: a drift is visible (the fit needs the rate-random-walk term)")
    return out


def characterize_arrays(gyro: np.ndarray, accel: np.ndarray, rate_hz: float) -> Characterization:
    n = len(gyro)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"sample rate {rate_hz} Hz: must be a finite number > 0")
    ch = Characterization(
        rate_hz=float(rate_hz),
        duration_s=n / rate_hz,
        samples=n,
        gyro=[allan_fit(gyro[:, i], rate_hz, GYRO_AXES[i]) for i in range(3)],
        accel=[allan_fit(accel[:, i], rate_hz, ACCEL_AXES[i]) for i in range(3)],
    )
    ch.warnings = stationarity_warnings(ch, accel)
    return ch


def flicker_noise(
    n: int, floor: float, rate_hz: float, rng: np.random.Generator, channels: int = 1
) -> np.ndarray:
    """Flicker (1/f) rate noise whose Allan deviation plateau is ``floor``.

    One-sided PSD S(f) = h / f with sigma_A^2 = 2 ln 2 h (IEEE 952), synthesised in the
    frequency domain (no DC). For simulation and tests."""
    h = floor**2 / (2 * np.log(2))
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    S = np.zeros_like(f)
    S[1:] = h / f[1:]
    amp = np.sqrt(S * n * rate_hz / 2.0)
    X = (
        amp[:, None]
        * (rng.normal(size=(len(f), channels)) + 1j * rng.normal(size=(len(f), channels)))
        / np.sqrt(2)
    )
    if n % 2 == 0:
        X[-1] = amp[-1, None] * rng.normal(size=channels)
    return np.fft.irfft(X, n=n, axis=0)


def plot_allan(ch: Characterization, path: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, fits, scale, unit, label in (
        (
            axes[0],
            ch.gyro,
            3600.0 / DEG,
            "deg/h",
            f"gyro: ARW {ch.gyro_arw_dpsh:.3g} deg/sqrt(h), floor {ch.gyro_bias_instability_dph:.3g} deg/h",
        ),
        (
            axes[1],
            ch.accel,
            1e6 / G0,
            "ug",
            f"accel: VRW {ch.accel_vrw_mpsph:.3g} m/s/sqrt(h), floor {ch.accel_bias_instability_ug:.3g} ug",
        ),
    ):
        for f in fits:
            (line,) = ax.loglog(f.tau_s, f.adev * scale, "o", ms=3, label=f"{f.channel} (Allan deviation)")
            ax.loglog(
                f.tau_s,
                f.model(f.tau_s) * scale,
                "-",
                color=line.get_color(),
                lw=1,
                label=f"{f.channel} fit N/sqrt(tau) + F + K",
            )
        ax.set_xlabel("averaging time tau, s")
        ax.set_ylabel(f"overlapping Allan deviation, {unit}")
        ax.set_title(label, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title or f"Allan deviation, {ch.duration_s / 3600:.2f} h at {ch.rate_hz:g} Hz", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _sig(x: float) -> float:
    """Six significant figures (a fixed number of decimals would round a small noise to 0)."""
    return float(f"{x:.6g}")


def to_profile(
    ch: Characterization, name: str, base: SensorProfile | None = None, notes_extra: str = ""
) -> SensorProfile:
    """A SensorProfile with the measured noise terms. The turn-on bias sigmas, scale
    factors and misalignments cannot be measured from one stationary log: they come
    from ``base`` (a SensorProfile) when given; otherwise the turn-on bias sigmas are
    set to the measured in-run floor (a LOWER bound: replace them)."""
    from ..config import SensorProfile

    if ch.unresolved:
        notes_extra = (
            f"; written as the record's resolution limit (the fit is below it): {', '.join(ch.unresolved)}"
            + notes_extra
        )
    if ch.warnings:
        notes_extra = (
            "; the record is not stationary (characterize warned): the noise figures are upper bounds"
            + notes_extra
        )
    measured = {
        "rate_hz": float(f"{ch.rate_hz:.6g}"),
        "gyro_arw_dpsh": _sig(ch.gyro_arw_dpsh),
        "gyro_bias_instability_dph": _sig(ch.gyro_bias_instability_dph),
        "accel_vrw_mpsph": _sig(ch.accel_vrw_mpsph),
        "accel_bias_instability_ug": _sig(ch.accel_bias_instability_ug),
    }
    if base is not None:
        d = base.model_dump()
        d.update(measured)
        d["name"] = name
        d["notes"] = (
            f"noise terms from `gyroservice characterize` ({ch.duration_s / 3600:.2f} h at {ch.rate_hz:g} "
            f"Hz); turn-on biases, scale factors and misalignments from {base.name!r}" + notes_extra
        )
    else:
        d = {
            "name": name,
            **measured,
            "gyro_bias_sigma_dph": _sig(ch.gyro_bias_instability_dph),
            "accel_bias_sigma_ug": _sig(ch.accel_bias_instability_ug),
            "notes": (
                f"noise terms from `gyroservice characterize` ({ch.duration_s / 3600:.2f} h at "
                f"{ch.rate_hz:g} Hz); "
                "turn-on bias sigmas NOT measured (set to the in-run floor, a lower bound): replace them"
                + notes_extra
            ),
        }
    return SensorProfile.model_validate(d)
