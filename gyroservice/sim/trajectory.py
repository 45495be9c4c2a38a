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

Named motions (:func:`named_motion`): ``still``, ``quay`` (issue 11's moored ship:
roll 3 deg / 10 s, pitch 1 deg / 6.7 s, yaw 0.5 deg / 20 s, heave 0.3 m / 8 s),
``quay-surge`` (the same plus surge 0.2 m / 25 s), ``settle`` (ISO 22090-1 settling
table: roll 5 deg / 15 s, pitch 5 deg / 6 s), and ``quay-random`` / ``quay-surge-random``:
the quay motions as narrow-band random processes, as a real sea makes them
(:func:`narrow_band`: each term becomes many components spread over +-15 % of its
frequency, random phases, the same variance), so that no estimator can lean on an
exact period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from ..earth import A_M, E2, OMEGA_IE_RAD_S, Site, normal_gravity_mps2, radii_m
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


def _sum(terms: tuple[Sinusoid, ...], t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out = [np.zeros_like(t_s), np.zeros_like(t_s), np.zeros_like(t_s)]
    for term in terms:
        for k, x in enumerate(term.derivatives(t_s)):
            out[k] = out[k] + x
    return out[0], out[1], out[2]


@dataclass(frozen=True)
class Motion:
    """Sinusoidal base motion: attitude terms in rad, translation terms in m
    (heave along down, surge along the mean heading, sway to starboard of it)."""

    roll: tuple[Sinusoid, ...] = ()
    pitch: tuple[Sinusoid, ...] = ()
    yaw: tuple[Sinusoid, ...] = ()
    heave: tuple[Sinusoid, ...] = ()
    surge: tuple[Sinusoid, ...] = ()
    sway: tuple[Sinusoid, ...] = ()

    def with_phases(self, rng: np.random.Generator) -> "Motion":
        """The same motion with every phase drawn uniformly (Monte Carlo)."""
        def draw(terms):
            return tuple(Sinusoid(s.amplitude, s.period_s, float(rng.uniform(0, 2 * np.pi))) for s in terms)

        return Motion(*(draw(getattr(self, k)) for k in ("roll", "pitch", "yaw", "heave", "surge", "sway")))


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
    return Motion(*(tuple(c for t in getattr(motion, k) for c in narrow_band(t))
                    for k in ("roll", "pitch", "yaw", "heave", "surge", "sway")))


#: The motions of issue 11 and ISO 22090-1 (amplitudes in deg and m, periods in s).
NAMED_MOTIONS: dict[str, Motion] = {
    "still": Motion(),
    "quay": Motion(roll=(_deg(3.0, 10.0),), pitch=(_deg(1.0, 6.7, 40.0),), yaw=(_deg(0.5, 20.0, 70.0),),
                   heave=(Sinusoid(0.3, 8.0, 1.0),)),
    "quay-surge": Motion(roll=(_deg(3.0, 10.0),), pitch=(_deg(1.0, 6.7, 40.0),), yaw=(_deg(0.5, 20.0, 70.0),),
                         heave=(Sinusoid(0.3, 8.0, 1.0),), surge=(Sinusoid(0.2, 25.0, 2.0),)),
    "settle": Motion(roll=(_deg(5.0, 15.0),), pitch=(_deg(5.0, 6.0, 30.0),)),
}
NAMED_MOTIONS["quay-random"] = _random(NAMED_MOTIONS["quay"])
NAMED_MOTIONS["quay-surge-random"] = _random(NAMED_MOTIONS["quay-surge"])


def named_motion(name: str) -> Motion:
    try:
        return NAMED_MOTIONS[name]
    except KeyError:
        raise ValueError(f"unknown motion {name!r}; choose one of {', '.join(NAMED_MOTIONS)}") from None


def _c_en(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(n, 3, 3) NED -> ECEF (columns: north, east, down in ECEF)."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    z = np.zeros_like(lat)
    return np.stack([np.stack([-sl * co, -so, -cl * co], -1),
                     np.stack([-sl * so, co, -cl * so], -1),
                     np.stack([cl, z, -sl], -1)], -2)


def _ecef(lat: float, lon: float, h: float) -> np.ndarray:
    rn = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return np.array([(rn + h) * np.cos(lat) * np.cos(lon), (rn + h) * np.cos(lat) * np.sin(lon),
                     (rn * (1.0 - E2) + h) * np.sin(lat)])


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


def _dcm_bn(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(n, 3, 3) NED -> body, vectorised :func:`gyroservice.attitude.dcm_bn_from_euler`."""
    cf, sf, ct, st, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([cp * ct, sp * ct, -st], -1),
                     np.stack([cp * st * sf - sp * cf, sp * st * sf + cp * cf, ct * sf], -1),
                     np.stack([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf], -1)], -2)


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
        return _dcm_bn(r, p, y)[0]

    def displacement_ned(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 3) displacement, velocity, acceleration in the mean position's NED frame (m, m/s, m/s^2)."""
        t = np.asarray(t_s, dtype=float)
        m = self.motion
        hv, su, sw = _sum(m.heave, t), _sum(m.surge, t), _sum(m.sway, t)
        ch, sh = np.cos(self.heading_rad), np.sin(self.heading_rad)
        return tuple(np.stack([su[k] * ch - sw[k] * sh, su[k] * sh + sw[k] * ch, hv[k]], -1) for k in range(3))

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
        v_n = np.einsum("nij,nj->ni", C_ne, v_e)
        return {"lat": lat, "lon": lon, "h": h, "v_n": v_n, "a_e": da @ C0.T, "v_e": v_e, "C_ne": C_ne}

    def _gravity_mps2(self, lat: np.ndarray, h: np.ndarray) -> np.ndarray:
        """WGS84 normal gravity near the mean position, to first order in the offsets
        (second-order terms are < 1e-13 m/s^2 for the metre-sized displacements here)."""
        s = self.site
        g0 = normal_gravity_mps2(s.latitude_rad, s.height_m)
        dg_dlat = (normal_gravity_mps2(s.latitude_rad + 1e-5, s.height_m)
                   - normal_gravity_mps2(s.latitude_rad - 1e-5, s.height_m)) / 2e-5
        dg_dh = (normal_gravity_mps2(s.latitude_rad, s.height_m + 1.0)
                 - normal_gravity_mps2(s.latitude_rad, s.height_m - 1.0)) / 2.0
        return g0 + dg_dlat * (lat - s.latitude_rad) + dg_dh * (h - s.height_m)

    def truth_rates(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) true angular rate w_ib (rad/s) and specific force (m/s^2), body FRD."""
        t = np.asarray(t_s, dtype=float)
        st = self.state(t)
        lat, h, v_n, C_ne = st["lat"], st["h"], st["v_n"], st["C_ne"]
        w_e = np.array([0.0, 0.0, OMEGA_IE_RAD_S])
        f_n = np.einsum("nij,nj->ni", C_ne, st["a_e"] + 2.0 * np.cross(w_e, st["v_e"]))
        f_n[:, 2] -= self._gravity_mps2(lat, h)
        rm, rn = radii_m(lat)
        w_ie = OMEGA_IE_RAD_S * np.stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)], -1)
        w_en = np.stack([v_n[:, 1] / (rn + h), -v_n[:, 0] / (rm + h), -v_n[:, 1] * np.tan(lat) / (rn + h)], -1)
        (roll, pitch, yaw), (dr, dp, dy) = self.euler_rad(t)
        C_bn = _dcm_bn(roll, pitch, yaw)
        w_nb = np.stack([dr - dy * np.sin(pitch),
                         dp * np.cos(roll) + dy * np.sin(roll) * np.cos(pitch),
                         -dp * np.sin(roll) + dy * np.cos(roll) * np.cos(pitch)], -1)
        w_ib = w_nb + np.einsum("nij,nj->ni", C_bn, w_ie + w_en)
        return w_ib, np.einsum("nij,nj->ni", C_bn, f_n)

    def increments(self, t_end_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) delta angle (rad) and delta velocity (m/s), body FRD, over the
        intervals [t - dt_s, t] for each ``t`` in ``t_end_s``."""
        t = np.asarray(t_end_s, dtype=float)
        nodes = (t - 0.5 * dt_s)[:, None] + 0.5 * dt_s * _GL_X[None, :]
        w, f = self.truth_rates(nodes.reshape(-1))
        wts = (0.5 * dt_s * _GL_W)[None, :, None]
        return (w.reshape(len(t), -1, 3) * wts).sum(1), (f.reshape(len(t), -1, 3) * wts).sum(1)


def simulate_trajectory(traj: Trajectory, errors: ImuErrors, rate_hz: float, duration_s: float,
                        seed: int | None = 0, block_s: float = 10.0, t0_s: float = 0.0) -> Iterator[ImuBlock]:
    """Yield blocks of ``duration_s`` of IMU data at ``rate_hz`` on ``traj``.

    Sample k covers [t0 + k dt, t0 + (k+1) dt] of the trajectory's time and is stamped
    at the interval's end. The block carries mean rates over the interval (increment /
    dt), as a delta-mode driver delivers them; the error model (``measure``: matrix and
    turn-on bias, then ARW/VRW white noise and the bias-instability drift) acts on
    those rates. The trajectory time runs from 0 at the start of the run."""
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
        g, a = noise.add(*measure(dth / dt, dv / dt, errors))
        yield ImuBlock(t0_s + t_end, g, a, np.ones(n, dtype=bool))
        k += n
