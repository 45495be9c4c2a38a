"""Trajectories of a moored or swaying unit and their exact IMU increments.

A trajectory is a mean pose (site, roll, pitch, heading) plus sinusoidal motion:

- attitude: roll, pitch and yaw each the mean plus a sum of sinusoids
  ``A sin(2 pi t / P + phase)`` (rad), C_nb(t) = Rz(yaw) Ry(pitch) Rx(roll) w.r.t. the
  local NED frame at the current position;
- translation: a displacement ``d_ned(t)`` (m) from the mean position, in the NED
  frame of that position: heave along down, surge along the mean heading, sway across
  it. The unit's ECEF position is r_e(t) = r_e0 + C_en0 d_ned(t) (a straight-line
  displacement in the tangent plane; its latitude, longitude and height follow).

The truth is then exact in WGS84 (no small-motion approximation):

    f_b    = C_bn C_ne (r_e'' + 2 w_ie x r_e') - C_bn [0, 0, g(L, h)]
    w_ib_b = w_nb_b(Euler rates) + C_bn (w_ie_n(L) + w_en_n(v_n, L, h))

with Coriolis, the transport rate w_en = [vE/(RN+h), -vN/(RM+h), -vE tan L/(RN+h)]
and WGS84 normal gravity at the current latitude and height. The increments of a
sample interval, delta angle = int w_ib_b dt and delta velocity = int f_b dt (what an
IMU integrates: coning and sculling are the user's job), come from 4-point
Gauss-Legendre quadrature per interval: exact to float64 for motion periods above
~0.1 s at 100 Hz. ``tests/test_trajectory.py`` checks them against pyins.

Named motions (:func:`named_motion`): ``still``, ``quay`` (a moored ship:
roll 3 deg / 10 s, pitch 1 deg / 6.7 s, yaw 0.5 deg / 20 s, heave 0.3 m / 8 s),
``quay-surge`` (the same plus surge 0.2 m / 25 s), ``settle`` (ISO 22090-1 settling
table: roll 5 deg / 15 s, pitch 5 deg / 6 s), and ``quay-random`` / ``quay-surge-random``:
the quay motions as narrow-band random processes, as a real sea makes them
(:func:`narrow_band`: each term becomes many components spread over +-15 % of its
frequency, random phases, the same variance), so that no estimator can lean on an
exact period.

The real bases (:data:`NAMED_MOTIONS`, amplitudes in deg and m):

- ``parked-engine``: a parked vehicle with its engine running: suspension rocking at
  1.6-2 Hz (narrow-band, roll 0.01, pitch 0.006, heave 0.2 mm), engine lines at 23 Hz
  (crank) with its half order at 11.5 Hz and its firing harmonic at 46 Hz (angular and
  linear, the engine speed wandering by +-2 %: 6-8 mg per-sample accelerometer spread at
  100 Hz; the public RLG recording of a parked car shows 13-18 mg, with its strongest lines
  near 46 Hz), and smooth tilt
  steps of 0.1-0.3 deg in roll and pitch once a minute (people and loads shifting, the
  suspension settling);
- ``boarding``: a platform or a small hull with people on it: random knocks (Gaussian
  bursts at 3-8 Hz in roll, pitch and heave, every ~8 s) and sustained small tilts
  (0.05-0.15 deg, held 20-40 s, then released);
- ``moored-yaw``: a moored ship whose head swings: roll 5 / 10 s, pitch 3 / 7 s, yaw
  1 / 12 s, surge 0.2 m / 25 s, heave 0.5 m / 8 s (sinusoids); ``moored-yaw-2deg``: yaw
  2 deg / 18 s;
- ``moored-yaw-random``, ``moored-yaw-2deg-random``, ``sea-random`` (all six motions,
  sway included) and every ``<name>-sea``: random seas, each term a narrow-band process
  with a JONSWAP-shaped spectrum peaked at its period (:func:`sea_spectrum`: 48 random-phase
  components at jittered frequencies, never periodic within a run, a wandering envelope);
- ``underway``: a ship that speeds up smoothly (60 s from t = 60 s) to 5 m/s along its
  heading and steams straight on, in a random sea (roll 3 / 10 s, pitch 1 / 7 s, yaw
  0.5 / 12 s, heave 0.3 m / 8 s).

Terms other than sinusoids (:class:`SmoothStep`, :class:`Burst`, :class:`Cruise`) follow the
same protocol: ``derivatives(t)`` (value, first and second derivative), ``redrawn(rng)``
(the Monte Carlo draw of :meth:`Motion.with_phases`) and ``max_frequency_hz`` (the
quadrature subdivides a sample interval so that it stays exact for the fastest term).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..attitude import dcm_bn_from_euler
from ..earth import A_M, E2, OMEGA_IE_RAD_S, Site, normal_gravity_mps2, radii_m
from ..quat import rotate
from ..samples import ImuBlock
from .imu import ImuErrors, NoiseSource, measure

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class Sinusoid:
    """``amplitude * sin(2 pi t / period_s + phase_rad)``; amplitude in rad or m."""

    amplitude: float
    period_s: float
    phase_rad: float = 0.0

    def derivatives(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second time derivative at ``t_s``."""
        w = 2.0 * np.pi / self.period_s
        arg = w * t_s + self.phase_rad
        s, c = np.sin(arg), np.cos(arg)
        return self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s

    @property
    def max_frequency_hz(self) -> float:
        return 1.0 / self.period_s

    def redrawn(self, rng: np.random.Generator) -> Sinusoid:
        """The same sinusoid with its phase drawn uniformly."""
        return Sinusoid(self.amplitude, self.period_s, float(rng.uniform(0, 2 * np.pi)))


class Term(Protocol):
    """One additive part of a motion coordinate (rad or m)."""

    @property
    def max_frequency_hz(self) -> float: ...

    def derivatives(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def redrawn(self, rng: np.random.Generator) -> Term: ...


def _smootherstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(u) = 6u^5 - 15u^4 + 10u^3 on [0, 1] (0 before, 1 after) and its first two
    derivatives in u: continuous up to the second derivative."""
    u = np.clip(u, 0.0, 1.0)
    return (
        u**3 * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * (1.0 - u) ** 2,
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    )


@dataclass(frozen=True)
class SmoothStep:
    """A change of ``amplitude`` (rad or m) from ``t_s`` over ``rise_s`` (a smootherstep:
    the rate and acceleration are continuous), held after: a tilt step of a parked
    vehicle, a person stepping on board. :meth:`redrawn` draws its sign."""

    amplitude: float
    t_s: float
    rise_s: float = 2.0

    def derivatives(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s0, s1, s2 = _smootherstep((np.asarray(t_s, dtype=float) - self.t_s) / self.rise_s)
        return self.amplitude * s0, self.amplitude * s1 / self.rise_s, self.amplitude * s2 / self.rise_s**2

    @property
    def max_frequency_hz(self) -> float:
        return 1.0 / self.rise_s

    def redrawn(self, rng: np.random.Generator) -> SmoothStep:
        return SmoothStep(self.amplitude * float(rng.choice([-1.0, 1.0])), self.t_s, self.rise_s)


@dataclass(frozen=True)
class Burst:
    """A knock: ``amplitude exp(-((t - t_s) / width_s)^2) sin(2 pi f (t - t_s) + phase)``
    (rad or m), smooth everywhere and back to zero a few widths after ``t_s``: the base
    rings and returns where it was. :meth:`redrawn` draws its phase."""

    amplitude: float
    t_s: float
    freq_hz: float
    width_s: float
    phase_rad: float = 0.0

    def derivatives(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t_s, dtype=float)
        out = [np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)]
        # beyond 6 widths the envelope is below 3e-16: exactly zero there (and cheap)
        inside = np.abs(t - self.t_s) < 6.0 * self.width_s
        if not inside.any():
            return out[0], out[1], out[2]
        x = t[inside] - self.t_s
        e = np.exp(-((x / self.width_s) ** 2))
        e1 = -2.0 * x / self.width_s**2 * e
        e2 = (4.0 * x * x / self.width_s**4 - 2.0 / self.width_s**2) * e
        w = 2.0 * np.pi * self.freq_hz
        sn, cs = np.sin(w * x + self.phase_rad), np.cos(w * x + self.phase_rad)
        a = self.amplitude
        for k, v in enumerate(
            (a * e * sn, a * (e1 * sn + e * w * cs), a * (e2 * sn + 2.0 * e1 * w * cs - e * w * w * sn))
        ):
            out[k][inside] = v
        return out[0], out[1], out[2]

    @property
    def max_frequency_hz(self) -> float:
        return self.freq_hz + 2.0 / self.width_s

    def redrawn(self, rng: np.random.Generator) -> Burst:
        return Burst(self.amplitude, self.t_s, self.freq_hz, self.width_s, float(rng.uniform(0, 2 * np.pi)))


def _ramp_integral(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """G(u) = int_0^u s, with s the smootherstep (0 before 0, 0.5 + (u - 1) after 1), and
    its first two derivatives (s, s')."""
    uc = np.clip(u, 0.0, 1.0)
    g = uc**6 - 3.0 * uc**5 + 2.5 * uc**4 + np.clip(u - 1.0, 0.0, None)
    s0, s1, _ = _smootherstep(u)
    return g, s0, s1


@dataclass(frozen=True)
class Cruise:
    """Travel (m) along a translation axis: the speed rises smoothly from 0 at ``t_s`` to
    ``speed_mps`` over ``ramp_s``, holds, and with a finite ``stop_s`` falls back to 0 over
    ``ramp_s`` from ``stop_s``: a straight leg under way. Deterministic (:meth:`redrawn`
    returns it unchanged)."""

    speed_mps: float
    t_s: float = 0.0
    ramp_s: float = 60.0
    stop_s: float = float("inf")

    def derivatives(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t_s, dtype=float)
        v, r = self.speed_mps, self.ramp_s
        g, s0, s1 = _ramp_integral((t - self.t_s) / r)
        x, xd, xdd = v * r * g, v * s0, v * s1 / r
        if np.isfinite(self.stop_s):
            g, s0, s1 = _ramp_integral((t - self.stop_s) / r)
            x, xd, xdd = x - v * r * g, xd - v * s0, xdd - v * s1 / r
        return x, xd, xdd

    @property
    def max_frequency_hz(self) -> float:
        return 1.0 / self.ramp_s

    def redrawn(self, rng: np.random.Generator) -> Cruise:
        return self


def _sum(terms: tuple[Term, ...], t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out = [np.zeros_like(t_s), np.zeros_like(t_s), np.zeros_like(t_s)]
    for term in terms:
        for k, x in enumerate(term.derivatives(t_s)):
            out[k] = out[k] + x
    return out[0], out[1], out[2]


AXES = ("roll", "pitch", "yaw", "heave", "surge", "sway")


@dataclass(frozen=True)
class Motion:
    """Base motion: attitude terms in rad, translation terms in m (heave along down,
    surge along the mean heading, sway to starboard of it); each coordinate the sum of
    its terms (:class:`Sinusoid`, :class:`SmoothStep`, :class:`Burst`, :class:`Cruise`)."""

    roll: tuple[Term, ...] = ()
    pitch: tuple[Term, ...] = ()
    yaw: tuple[Term, ...] = ()
    heave: tuple[Term, ...] = ()
    surge: tuple[Term, ...] = ()
    sway: tuple[Term, ...] = ()

    def with_phases(self, rng: np.random.Generator) -> Motion:
        """The same motion with every random part drawn (Monte Carlo): sinusoid and burst
        phases uniformly, step signs at random; travel unchanged."""
        return Motion(*(tuple(term.redrawn(rng) for term in getattr(self, k)) for k in AXES))

    def __add__(self, other: Motion) -> Motion:
        return Motion(*(getattr(self, k) + getattr(other, k) for k in AXES))

    @property
    def max_frequency_hz(self) -> float:
        """The fastest term's frequency (Hz; 0 for no motion)."""
        return max((term.max_frequency_hz for k in AXES for term in getattr(self, k)), default=0.0)


def _deg(a_deg: float, period_s: float, phase_deg: float = 0.0) -> Sinusoid:
    return Sinusoid(np.radians(a_deg), period_s, np.radians(phase_deg))


def narrow_band(term: Sinusoid, n: int = 24, rel_bandwidth: float = 0.3) -> tuple[Sinusoid, ...]:
    """A narrow-band random process with the variance of ``term`` (amplitude^2 / 2):
    ``n`` equal components at frequencies spread evenly over ``rel_bandwidth`` of its
    frequency (centred), each of amplitude ``term.amplitude * sqrt(1 / n)``. With the
    phases drawn (:meth:`Motion.with_phases`) this is a Gaussian process to a good
    approximation (central limit over ``n``); it repeats only after ``n / (bw f0)``
    (here 24 / (0.3 f0) = 80 periods, longer than any alignment window)."""
    f0 = 1.0 / term.period_s
    f = f0 * (1.0 + rel_bandwidth * ((np.arange(n) + 0.5) / n - 0.5))
    a = term.amplitude / np.sqrt(n)
    return tuple(Sinusoid(a, 1.0 / float(fk), term.phase_rad + 2.4 * k) for k, fk in enumerate(f))


def _random(motion: Motion) -> Motion:
    return Motion(*(tuple(c for t in getattr(motion, k) for c in narrow_band(t)) for k in AXES))


def sea_spectrum(term: Sinusoid, n: int = 48, gamma: float = 7.0, seed: int = 0) -> tuple[Sinusoid, ...]:
    """A random sea's narrow-band process with the variance of ``term`` (amplitude^2 / 2)
    and its spectral peak at ``term.period_s``: ``n`` components over 0.7-1.6 f0 weighted by
    a JONSWAP shape S(f) ~ f^-5 exp(-5/4 (f0/f)^4) gamma^exp(-(f - f0)^2 / (2 s^2 f0^2))
    (s = 0.07 below f0, 0.09 above; ``gamma`` 7: a hull's response, narrower than the
    open-sea 3.3), each at a frequency jittered inside its bin (drawn from ``seed``) so the
    sum never repeats, phases from ``term.phase_rad`` (drawn again by
    :meth:`Motion.with_phases`). The envelope wanders: Rayleigh-like, correlation time
    about 1 / (bandwidth) ~ 5-8 periods."""
    rng = np.random.default_rng(seed)
    f0 = 1.0 / term.period_s
    edges = np.linspace(0.7 * f0, 1.6 * f0, n + 1)
    f = edges[:-1] + np.diff(edges) * rng.uniform(0.1, 0.9, n)
    sig = np.where(f <= f0, 0.07, 0.09)
    spec = (
        f**-5.0 * np.exp(-1.25 * (f0 / f) ** 4) * gamma ** np.exp(-((f - f0) ** 2) / (2.0 * sig**2 * f0**2))
    )
    var = spec * np.diff(edges)
    amp = term.amplitude * np.sqrt(var / var.sum())
    ph = term.phase_rad + rng.uniform(0.0, 2.0 * np.pi, n)
    return tuple(Sinusoid(float(a), 1.0 / float(fk), float(p)) for a, fk, p in zip(amp, f, ph, strict=False))


def random_sea(motion: Motion) -> Motion:
    """``motion`` with every sinusoid replaced by a random sea's narrow-band process of the
    same variance and peak period (:func:`sea_spectrum`); other terms (steps, bursts,
    travel) kept. Each term gets its own frequency jitter."""
    out = []
    for i, k in enumerate(AXES):
        terms: list[Term] = []
        for j, t in enumerate(getattr(motion, k)):
            terms.extend(sea_spectrum(t, seed=100 * i + j) if isinstance(t, Sinusoid) else (t,))
        out.append(tuple(terms))
    return Motion(*out)


def _band(term: Sinusoid, rel_bandwidth: float, n: int = 24) -> tuple[Sinusoid, ...]:
    return narrow_band(term, n=n, rel_bandwidth=rel_bandwidth)


def parked_engine(duration_s: float = 3600.0, step_every_s: float = 60.0, seed: int = 1) -> Motion:
    """A parked vehicle with its engine running (see the module docstring): suspension
    rocking (narrow-band about 1.8 / 1.6 Hz), engine lines 11.5 / 23 / 46 Hz, and tilt steps
    of 0.1-0.3 deg in roll and pitch every ``step_every_s`` (sizes and signs from ``seed``)."""
    rng = np.random.default_rng(seed)
    deg = np.radians
    roll: list[Term] = list(_band(Sinusoid(deg(0.01), 1 / 1.8), 0.3))
    pitch: list[Term] = list(_band(Sinusoid(deg(0.006), 1 / 1.6, 1.0), 0.3))
    yaw: list[Term] = []
    heave: list[Term] = list(_band(Sinusoid(2e-4, 1 / 1.8, 2.0), 0.3))
    surge: list[Term] = []
    sway: list[Term] = []
    # engine lines: angular rate amplitudes 0.005 / 0.02 / 0.03 deg/s and accelerations
    # 2 / 4 / 12 mg at 11.5 / 23 / 46 Hz, the engine speed wandering +-2 %
    for h, (f, rate_dps, acc_mg) in enumerate(
        ((11.5, 0.005, 2.0), (23.0, 0.02, 4.0), (46.0, 0.03, 12.0)), start=1
    ):
        w = 2 * np.pi * f
        ang, disp = deg(rate_dps) / w, acc_mg * 9.80665e-3 / w**2
        for axis, a, ph in ((roll, ang, 0.3), (pitch, 0.7 * ang, 1.1), (yaw, 0.7 * ang, 2.0)):
            axis.extend(_band(Sinusoid(a, 1 / f, ph * h), 0.04, n=8))
        for axis, a, ph in ((heave, disp, 0.5), (surge, 0.5 * disp, 1.7), (sway, 0.5 * disp, 2.9)):
            axis.extend(_band(Sinusoid(a, 1 / f, ph * h), 0.04, n=8))
    for t in np.arange(step_every_s, duration_s, step_every_s):
        roll.append(SmoothStep(deg(rng.uniform(0.1, 0.3)) * rng.choice([-1, 1]), float(t), 2.0))
        pitch.append(SmoothStep(deg(rng.uniform(0.1, 0.3)) * rng.choice([-1, 1]), float(t) + 0.5, 2.0))
    return Motion(tuple(roll), tuple(pitch), tuple(yaw), tuple(heave), tuple(surge), tuple(sway))


def boarding(duration_s: float = 3600.0, knock_every_s: float = 8.0, seed: int = 2) -> Motion:
    """People boarding a platform or a small hull (see the module docstring): knocks every
    ``knock_every_s`` on average (Gaussian bursts at 3-8 Hz, 0.02-0.05 deg, heave 0.5-1.5 mm)
    and sustained tilts of 0.05-0.15 deg held 20-40 s; times and sizes from ``seed``."""
    rng = np.random.default_rng(seed)
    deg = np.radians
    roll: list[Term] = []
    pitch: list[Term] = []
    heave: list[Term] = []
    t = float(rng.exponential(knock_every_s))
    while t < duration_s:
        f = float(rng.uniform(3.0, 8.0))
        width = float(rng.uniform(0.15, 0.4))
        roll.append(
            Burst(
                deg(rng.uniform(0.02, 0.05)) * rng.choice([-1, 1]), t, f, width, float(rng.uniform(0, 6.28))
            )
        )
        pitch.append(
            Burst(
                deg(rng.uniform(0.01, 0.03)) * rng.choice([-1, 1]), t, f, width, float(rng.uniform(0, 6.28))
            )
        )
        heave.append(Burst(float(rng.uniform(0.5e-3, 1.5e-3)), t, f, width, float(rng.uniform(0, 6.28))))
        t += float(rng.exponential(knock_every_s))
    t = float(rng.uniform(10.0, 40.0))
    while t < duration_s:
        hold = float(rng.uniform(20.0, 40.0))
        axis = roll if rng.uniform() < 0.5 else pitch
        a = deg(rng.uniform(0.05, 0.15)) * rng.choice([-1, 1])
        axis.extend((SmoothStep(a, t, 1.5), SmoothStep(-a, t + hold, 1.5)))
        t += hold + float(rng.uniform(20.0, 60.0))
    return Motion(tuple(roll), tuple(pitch), (), tuple(heave))


#: The named motions (a moored or swaying ship) and ISO 22090-1's (amplitudes in deg and m, periods in s).
NAMED_MOTIONS: dict[str, Motion] = {
    "still": Motion(),
    "quay": Motion(
        roll=(_deg(3.0, 10.0),),
        pitch=(_deg(1.0, 6.7, 40.0),),
        yaw=(_deg(0.5, 20.0, 70.0),),
        heave=(Sinusoid(0.3, 8.0, 1.0),),
    ),
    "quay-surge": Motion(
        roll=(_deg(3.0, 10.0),),
        pitch=(_deg(1.0, 6.7, 40.0),),
        yaw=(_deg(0.5, 20.0, 70.0),),
        heave=(Sinusoid(0.3, 8.0, 1.0),),
        surge=(Sinusoid(0.2, 25.0, 2.0),),
    ),
    "settle": Motion(roll=(_deg(5.0, 15.0),), pitch=(_deg(5.0, 6.0, 30.0),)),
}
NAMED_MOTIONS["quay-random"] = _random(NAMED_MOTIONS["quay"])
NAMED_MOTIONS["quay-surge-random"] = _random(NAMED_MOTIONS["quay-surge"])
#: The real bases (module docstring).
NAMED_MOTIONS["parked-engine"] = parked_engine()
NAMED_MOTIONS["boarding"] = boarding()
NAMED_MOTIONS["moored-yaw"] = Motion(
    roll=(_deg(5.0, 10.0),),
    pitch=(_deg(3.0, 7.0, 40.0),),
    yaw=(_deg(1.0, 12.0, 70.0),),
    heave=(Sinusoid(0.5, 8.0, 1.0),),
    surge=(Sinusoid(0.2, 25.0, 2.0),),
)
NAMED_MOTIONS["moored-yaw-2deg"] = Motion(
    roll=(_deg(5.0, 10.0),),
    pitch=(_deg(3.0, 7.0, 40.0),),
    yaw=(_deg(2.0, 18.0, 70.0),),
    heave=(Sinusoid(0.5, 8.0, 1.0),),
    surge=(Sinusoid(0.2, 25.0, 2.0),),
)
NAMED_MOTIONS["moored-yaw-random"] = random_sea(NAMED_MOTIONS["moored-yaw"])
NAMED_MOTIONS["moored-yaw-2deg-random"] = random_sea(NAMED_MOTIONS["moored-yaw-2deg"])
NAMED_MOTIONS["sea-random"] = random_sea(
    Motion(
        roll=(_deg(5.0, 10.0),),
        pitch=(_deg(3.0, 7.0, 40.0),),
        yaw=(_deg(2.0, 15.0, 70.0),),
        heave=(Sinusoid(0.5, 8.0, 1.0),),
        surge=(Sinusoid(0.2, 25.0, 2.0),),
        sway=(Sinusoid(0.3, 20.0, 3.0),),
    )
)
NAMED_MOTIONS["underway"] = random_sea(
    Motion(
        roll=(_deg(3.0, 10.0),),
        pitch=(_deg(1.0, 7.0, 40.0),),
        yaw=(_deg(0.5, 12.0, 70.0),),
        heave=(Sinusoid(0.3, 8.0, 1.0),),
    )
) + Motion(surge=(Cruise(5.0, 60.0, 60.0),))
for _name in ("quay", "quay-surge", "settle"):
    NAMED_MOTIONS[f"{_name}-sea"] = random_sea(NAMED_MOTIONS[_name])


def named_motion(name: str) -> Motion:
    try:
        return NAMED_MOTIONS[name]
    except KeyError:
        raise ValueError(f"unknown motion {name!r}; choose one of {', '.join(NAMED_MOTIONS)}") from None


def _c_en(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(n, 3, 3) NED -> ECEF (columns: north, east, down in ECEF)."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    z = np.zeros_like(lat)
    return np.stack(
        [
            np.stack([-sl * co, -so, -cl * co], -1),
            np.stack([-sl * so, co, -cl * so], -1),
            np.stack([cl, z, -sl], -1),
        ],
        -2,
    )


def _ecef(lat: float, lon: float, h: float) -> np.ndarray:
    rn = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return np.array(
        [
            (rn + h) * np.cos(lat) * np.cos(lon),
            (rn + h) * np.cos(lat) * np.sin(lon),
            (rn * (1.0 - E2) + h) * np.sin(lat),
        ]
    )


def _geodetic(r_e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, 3) ECEF -> latitude, longitude (rad), height (m); fixed-point iteration,
    converged to < 1e-15 rad after 5 steps within kilometres of the surface."""
    x, y, z = r_e[:, 0], r_e[:, 1], r_e[:, 2]
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - E2))
    for _ in range(6):
        rn = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - rn
        lat = np.arctan2(z, p * (1.0 - E2 * rn / (rn + h)))
    rn = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return lat, np.arctan2(y, x), p / np.cos(lat) - rn


@dataclass(frozen=True)
class Trajectory:
    """A mean pose plus a :class:`Motion`. Angles in rad."""

    site: Site
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    heading_rad: float = 0.0
    motion: Motion = field(default_factory=Motion)

    def euler_rad(self, t_s: np.ndarray) -> tuple[tuple[np.ndarray, ...], ...]:
        """((roll, pitch, yaw), their rates) at ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        r = _sum(self.motion.roll, t)
        p = _sum(self.motion.pitch, t)
        y = _sum(self.motion.yaw, t)
        return (r[0] + self.roll_rad, p[0] + self.pitch_rad, y[0] + self.heading_rad), (r[1], p[1], y[1])

    def C_bn(self, t_s: float) -> np.ndarray:
        """True NED -> body at time ``t_s``."""
        (r, p, y), _ = self.euler_rad(np.array([float(t_s)]))
        return dcm_bn_from_euler(r, p, y)[0]

    def displacement_ned(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 3) displacement, velocity, acceleration in the mean position's NED frame (m, m/s, m/s^2)."""
        t = np.asarray(t_s, dtype=float)
        m = self.motion
        hv, su, sw = _sum(m.heave, t), _sum(m.surge, t), _sum(m.sway, t)
        ch, sh = np.cos(self.heading_rad), np.sin(self.heading_rad)
        d, v, a = (np.stack([su[k] * ch - sw[k] * sh, su[k] * sh + sw[k] * ch, hv[k]], -1) for k in range(3))
        return d, v, a

    def state(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Position (lat, lon rad, height m), NED velocity (m/s) at ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        s = self.site
        C0 = _c_en(np.array([s.latitude_rad]), np.array([s.longitude_rad]))[0]
        d, dv, da = self.displacement_ned(t)
        r_e = _ecef(s.latitude_rad, s.longitude_rad, s.height_m) + d @ C0.T
        lat, lon, h = _geodetic(r_e)
        C_ne = np.transpose(_c_en(lat, lon), (0, 2, 1))
        v_e = dv @ C0.T
        v_n = rotate(C_ne, v_e)
        return {"lat": lat, "lon": lon, "h": h, "v_n": v_n, "a_e": da @ C0.T, "v_e": v_e, "C_ne": C_ne}

    def _gravity_mps2(self, lat: np.ndarray, h: np.ndarray) -> np.ndarray:
        """WGS84 normal gravity near the mean position, to first order in the offsets
        (second-order terms are < 1e-13 m/s^2 for the metre-sized displacements here)."""
        s = self.site
        g0 = normal_gravity_mps2(s.latitude_rad, s.height_m)
        dg_dlat = (
            normal_gravity_mps2(s.latitude_rad + 1e-5, s.height_m)
            - normal_gravity_mps2(s.latitude_rad - 1e-5, s.height_m)
        ) / 2e-5
        dg_dh = (
            normal_gravity_mps2(s.latitude_rad, s.height_m + 1.0)
            - normal_gravity_mps2(s.latitude_rad, s.height_m - 1.0)
        ) / 2.0
        return g0 + dg_dlat * (lat - s.latitude_rad) + dg_dh * (h - s.height_m)

    def truth_rates(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) true angular rate w_ib (rad/s) and specific force (m/s^2), body FRD."""
        t = np.asarray(t_s, dtype=float)
        st = self.state(t)
        lat, h, v_n, C_ne = st["lat"], st["h"], st["v_n"], st["C_ne"]
        w_e = np.array([0.0, 0.0, OMEGA_IE_RAD_S])
        f_n = rotate(C_ne, st["a_e"] + 2.0 * np.cross(w_e, st["v_e"]))
        f_n[:, 2] -= self._gravity_mps2(lat, h)
        rm, rn = radii_m(lat)
        w_ie = OMEGA_IE_RAD_S * np.stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)], -1)
        w_en = np.stack(
            [v_n[:, 1] / (rn + h), -v_n[:, 0] / (rm + h), -v_n[:, 1] * np.tan(lat) / (rn + h)], -1
        )
        (roll, pitch, yaw), (dr, dp, dy) = self.euler_rad(t)
        C_bn = dcm_bn_from_euler(roll, pitch, yaw)
        w_nb = np.stack(
            [
                dr - dy * np.sin(pitch),
                dp * np.cos(roll) + dy * np.sin(roll) * np.cos(pitch),
                -dp * np.sin(roll) + dy * np.cos(roll) * np.cos(pitch),
            ],
            -1,
        )
        w_ib = w_nb + rotate(C_bn, w_ie + w_en)
        return w_ib, rotate(C_bn, f_n)

    def increments(self, t_end_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) delta angle (rad) and delta velocity (m/s), body FRD, over the
        intervals [t - dt_s, t] for each ``t`` in ``t_end_s``."""
        t = np.asarray(t_end_s, dtype=float)
        # sub-intervals so that each spans at most 1/6 of the fastest term's period
        m = max(1, int(np.ceil(6.0 * dt_s * self.motion.max_frequency_hz)))
        if m == 1:  # one interval: the nodes exactly as they always were (bit-identical output)
            nodes = (t - 0.5 * dt_s)[:, None] + 0.5 * dt_s * _GL_X[None, :]
        else:
            h = dt_s / m
            starts = (t - dt_s)[:, None] + h * np.arange(m)[None, :]
            nodes = (starts + 0.5 * h)[:, :, None] + 0.5 * h * _GL_X[None, None, :]
        w, f = self.truth_rates(nodes.reshape(-1))
        wts = np.tile(0.5 * (dt_s / m) * _GL_W, m)[None, :, None]
        return (w.reshape(len(t), -1, 3) * wts).sum(1), (f.reshape(len(t), -1, 3) * wts).sum(1)


def simulate_trajectory(
    traj: Trajectory,
    errors: ImuErrors,
    rate_hz: float,
    duration_s: float,
    seed: int | None = 0,
    block_s: float = 10.0,
    t0_s: float = 0.0,
) -> Iterator[ImuBlock]:
    """Yield blocks of ``duration_s`` of IMU data at ``rate_hz`` on ``traj``.

    Sample k covers [t0 + k dt, t0 + (k+1) dt] of the trajectory's time and is stamped
    at the interval's end. The block carries mean rates over the interval (increment /
    dt), as a delta-mode driver delivers them; the error model (``measure``: matrix and
    turn-on bias, then ARW/VRW white noise and the bias-instability drift) acts on
    those rates, then the real-unit parts (bias steps at their run times, integer-count
    quantisation: :meth:`NoiseSource.output`). The trajectory time runs from 0 at the
    start of the run."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n_total = int(round(duration_s * rate_hz))
    per_block = max(1, int(round(block_s * rate_hz)))
    noise = NoiseSource(errors, dt, rng)
    k = 0
    while k < n_total:
        n = min(per_block, n_total - k)
        t_end = (k + 1 + np.arange(n)) * dt
        dth, dv = traj.increments(t_end, dt)
        g, a = noise.output(t_end, *measure(dth / dt, dv / dt, errors))
        yield ImuBlock(t0_s + t_end, g, a, np.ones(n, dtype=bool))
        k += n
