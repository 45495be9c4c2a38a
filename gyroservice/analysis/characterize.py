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

Memory: Allan deviation needs the whole series; :func:`load_log` keeps it in memory
(a 1 h log at 100 Hz is 360 000 x 6 float64 = 17 MB; 10 h at 200 Hz is 350 MB).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..constants import G0_MPS2, RAD_PER_DEG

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

    def model(self, tau):
        tau = np.asarray(tau, dtype=float)
        return np.sqrt(self.random_walk**2 / tau + self.floor**2 + self.rate_random_walk**2 * tau / 3)


@dataclass
class Characterization:
    rate_hz: float
    duration_s: float
    samples: int
    gyro: list  # AllanFit per axis
    accel: list

    # the profile figures: RMS over the three axes of each sensor triad
    @staticmethod
    def _rms(vals):
        return float(np.sqrt(np.mean(np.square(vals))))

    @property
    def gyro_arw_dpsh(self) -> float:
        return self._rms([f.random_walk for f in self.gyro]) / DEG * 60.0

    @property
    def gyro_bias_instability_dph(self) -> float:
        return self._rms([f.floor for f in self.gyro]) / DEG * 3600.0

    @property
    def gyro_rrw_dph_sqrt_h(self) -> float:
        return self._rms([f.rate_random_walk for f in self.gyro]) / DEG * 3600.0 * 60.0

    @property
    def accel_vrw_mpsph(self) -> float:
        return self._rms([f.random_walk for f in self.accel]) * 60.0

    @property
    def accel_bias_instability_ug(self) -> float:
        return self._rms([f.floor for f in self.accel]) / G0 * 1e6

    def to_json_dict(self) -> dict:
        def ch(f: AllanFit, rw_unit, rw_scale, fl_unit, fl_scale):
            return {"channel": f.channel, f"random_walk_{rw_unit}": f.random_walk * rw_scale,
                    f"floor_{fl_unit}": f.floor * fl_scale, f"ieee952_B_{fl_unit}": f.floor * fl_scale / FLICKER_B_FACTOR,
                    f"min_adev_{fl_unit}": f.min_adev * fl_scale, "tau_at_min_s": f.tau_min_s,
                    "rate_random_walk_si": f.rate_random_walk,
                    "tau_s": f.tau_s.tolist(), "adev_si": f.adev.tolist()}

        return {
            "rate_hz": self.rate_hz, "duration_s": self.duration_s, "samples": self.samples,
            "gyro_arw_dpsh": self.gyro_arw_dpsh, "gyro_bias_instability_dph": self.gyro_bias_instability_dph,
            "gyro_bias_instability_ieee952_B_dph": self.gyro_bias_instability_dph / FLICKER_B_FACTOR,
            "gyro_rate_random_walk_dph_sqrt_h": self.gyro_rrw_dph_sqrt_h,
            "accel_vrw_mpsph": self.accel_vrw_mpsph, "accel_bias_instability_ug": self.accel_bias_instability_ug,
            "gyro": [ch(f, "dpsh", 60.0 / DEG, "dph", 3600.0 / DEG) for f in self.gyro],
            "accel": [ch(f, "mpsph", 60.0, "ug", 1e6 / G0) for f in self.accel],
        }


def load_log(path: str | Path, rate_hz: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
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
    m = np.unique(np.round(np.logspace(0, np.log10(m_max), max(2, int(np.log10(m_max) * per_decade) + 1))).astype(int))
    return m / rate_hz


def allan_fit(x: np.ndarray, rate_hz: float, channel: str = "") -> AllanFit:
    """Overlapping Allan deviation of one rate channel and the NNLS fit of N, F, K."""
    import allantools
    from scipy.optimize import nnls

    x = np.asarray(x, dtype=float)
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
    A = np.column_stack([1.0 / tau, np.ones_like(tau), tau / 3.0])
    c2, r2 = nnls(A[:, :2] * w[:, None], ad**2 * w)
    c3, r3 = nnls(A * w[:, None], ad**2 * w)
    # the rate-random-walk term only when the data demand it (chi^2 drop > 9): on an hour of
    # a navigation-grade sensor it is not identifiable and would eat the floor
    c = c3 if r2**2 - r3**2 > 9.0 else np.array([c2[0], c2[1], 0.0])
    k = int(np.argmin(ad))
    return AllanFit(channel, float(np.sqrt(c[0])), float(np.sqrt(c[1])), float(np.sqrt(c[2])), tau, ad, ade,
                    float(ad[k]), float(tau[k]))


def characterize_arrays(gyro: np.ndarray, accel: np.ndarray, rate_hz: float) -> Characterization:
    n = len(gyro)
    return Characterization(
        rate_hz=float(rate_hz), duration_s=n / rate_hz, samples=n,
        gyro=[allan_fit(gyro[:, i], rate_hz, GYRO_AXES[i]) for i in range(3)],
        accel=[allan_fit(accel[:, i], rate_hz, ACCEL_AXES[i]) for i in range(3)],
    )


def flicker_noise(n: int, floor: float, rate_hz: float, rng: np.random.Generator, channels: int = 1) -> np.ndarray:
    """Flicker (1/f) rate noise whose Allan deviation plateau is ``floor``.

    One-sided PSD S(f) = h / f with sigma_A^2 = 2 ln 2 h (IEEE 952), synthesised in the
    frequency domain (no DC). For simulation and tests."""
    h = floor**2 / (2 * np.log(2))
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    S = np.zeros_like(f)
    S[1:] = h / f[1:]
    amp = np.sqrt(S * n * rate_hz / 2.0)
    X = amp[:, None] * (rng.normal(size=(len(f), channels)) + 1j * rng.normal(size=(len(f), channels))) / np.sqrt(2)
    if n % 2 == 0:
        X[-1] = amp[-1, None] * rng.normal(size=channels)
    return np.fft.irfft(X, n=n, axis=0)


def plot_allan(ch: Characterization, path: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, fits, scale, unit, label in (
        (axes[0], ch.gyro, 3600.0 / DEG, "deg/h", f"gyro: ARW {ch.gyro_arw_dpsh:.3g} deg/sqrt(h), floor {ch.gyro_bias_instability_dph:.3g} deg/h"),
        (axes[1], ch.accel, 1e6 / G0, "ug", f"accel: VRW {ch.accel_vrw_mpsph:.3g} m/s/sqrt(h), floor {ch.accel_bias_instability_ug:.3g} ug"),
    ):
        for f in fits:
            line, = ax.loglog(f.tau_s, f.adev * scale, "o", ms=3, label=f"{f.channel} (Allan deviation)")
            ax.loglog(f.tau_s, f.model(f.tau_s) * scale, "-", color=line.get_color(), lw=1, label=f"{f.channel} fit N/sqrt(tau) + F + K")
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


def to_profile(ch: Characterization, name: str, base=None, notes_extra: str = ""):
    """A SensorProfile with the measured noise terms. The turn-on bias sigmas, scale
    factors and misalignments cannot be measured from one stationary log: they come
    from ``base`` (a SensorProfile) when given; otherwise the turn-on bias sigmas are
    set to the measured in-run floor (a LOWER bound: replace them)."""
    from ..config import SensorProfile

    measured = {
        "rate_hz": float(f"{ch.rate_hz:.6g}"),
        "gyro_arw_dpsh": round(ch.gyro_arw_dpsh, 8),
        "gyro_bias_instability_dph": round(ch.gyro_bias_instability_dph, 8),
        "accel_vrw_mpsph": round(ch.accel_vrw_mpsph, 8),
        "accel_bias_instability_ug": round(ch.accel_bias_instability_ug, 6),
    }
    if base is not None:
        d = base.model_dump()
        d.update(measured)
        d["name"] = name
        d["notes"] = (f"noise terms from `gyroservice characterize` ({ch.duration_s / 3600:.2f} h at {ch.rate_hz:g} Hz); "
                      f"turn-on biases, scale factors and misalignments from {base.name!r}" + notes_extra)
    else:
        d = {"name": name, **measured,
             "gyro_bias_sigma_dph": round(ch.gyro_bias_instability_dph, 8),
             "accel_bias_sigma_ug": round(ch.accel_bias_instability_ug, 6),
             "notes": (f"noise terms from `gyroservice characterize` ({ch.duration_s / 3600:.2f} h at {ch.rate_hz:g} Hz); "
                       "turn-on bias sigmas NOT measured (set to the in-run floor, a lower bound): replace them" + notes_extra)}
    return SensorProfile.model_validate(d)
