"""Hot start: the last good solution, kept across a restart, taken back only if the unit has
not moved while it was off. Pure and synchronous (the state file's I/O is the daemon's and
``replay``'s: :mod:`gyroservice.state_file`).

:class:`SavedSolution` is what is kept: the attitude (quaternion, body FRD to NED, in the
IMU's axes), the heading and tilt 1-sigma, the gyro and accelerometer bias estimates (NED,
None where one position cannot observe them), the site, the data time and the UTC wall time
of the save, the sensor's identity (:func:`sensor_identity`) and the method that found it.

:class:`HotStart` decides at start, from the first windows of data, and keeps checking while
the restored heading is published, until the normal alignment confirms or replaces it:

* **age**: at most ``max_age_s`` (data time between two recordings that carry absolute time,
  else the wall clock); a save dated after now is refused;
* **tilt**: roll and pitch from the mean specific force agree with the saved ones within
  ``K_SIGMA`` times the combined sigma of the saved tilt, the accelerometers' white noise over
  the data and their turn-on repeatability (sqrt 2 x the profile's bias sigma: two turn-ons);
  the check waits until that bound excludes a ``TILT_TO_EXCLUDE_DEG`` tilt with margin;
* **no rotation beyond the noise**: the mean rate, levelled with the measured tilt, has the
  Earth's horizontal and vertical components within ``K_SIGMA`` of the gyros' noise and
  turn-on repeatability, and the scatter of 0.1 s means is within ``SCATTER_FACTOR`` of the
  white noise (a swaying or vibrating base is not judged: it is a cold start);
* **heading**: the direction of the horizontal Earth rate (a one-position gyrocompass over
  the data so far) agrees with the saved heading within ``K_SIGMA`` times the combined sigma:
  the gyro noise and turn-on repeatability over the horizontal Earth rate, and the saved
  sigma grown for the outage. The check waits (up to ``MAX_CHECK_S``) until that bound excludes
  a ``TURN_TO_EXCLUDE_DEG`` turn with margin; a sensor that cannot get there (a MEMS unit)
  is not restored;
* **identity** and **site**: the same sensor and configuration (:func:`sensor_identity`),
  saved within ``MAX_SITE_DISTANCE_M`` of the configured site.

The restored heading's sigma grows with the outage as a gyro that had kept integrating its
bias instability: sigma^2 = sigma_saved^2 + (b_inst * age)^2 (:func:`grown_sigma_rad`).

:class:`StartInfo` is the start's bookkeeping the status and ``replay`` show: how the daemon
started (``cold``, ``restored``, ``under way``) and the data time from the first sample to the
first heading. The alignment under way sets ``kind`` to :data:`START_UNDER_WAY`.
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..attitude import dcm_bn_from_euler, euler_from_dcm_bn
from ..constants import DEG_PER_RAD, OMEGA_IE_RAD_S, RAD_PER_DEG
from ..earth import Site
from ..quat import quat_from_dcm, quat_to_dcm
from ..samples import ImuBlock

__all__ = [
    "START_COLD",
    "START_RESTORED",
    "START_UNDER_WAY",
    "HotStart",
    "HotStartVerdict",
    "SavedSolution",
    "StartInfo",
    "grown_sigma_rad",
    "sensor_identity",
]

START_COLD = "cold"
START_RESTORED = "restored"
START_UNDER_WAY = "under way"

#: the first decision comes after this much data (s); the classifier's window ends it
CHECK_S = 1.0
#: no decision by then: not restored (s of data)
MAX_CHECK_S = 30.0
#: the bounds of the checks, in their combined sigmas
K_SIGMA = 3.0
#: a turn / a tilt of this much while off must be excluded (the bound at most half of it)
TURN_TO_EXCLUDE_DEG = 10.0
TILT_TO_EXCLUDE_DEG = 1.0
#: the rms of 0.1 s rate means may be this many times the profile's white noise
SCATTER_FACTOR = 5.0
#: ... or, whichever is larger, this (deg/h): quantisation and filtered noise at 0.1 s
SCATTER_FLOOR_DPH = 5.0
SUB_S = 0.1
#: the specific force may differ from gravity by this (mg) beyond its noise bound
ACCEL_FLOOR_MG = 1.0
#: a restored heading whose grown sigma is above this (deg) is worth nothing: not restored
MAX_RESTORED_SIGMA_DEG = 2.0
#: saved farther than this from the configured site (m): another site, not restored
MAX_SITE_DISTANCE_M = 1000.0
#: a save up to this far ahead of now (s) is clock jitter (NTP's step), counted as age 0
FUTURE_TOLERANCE_S = 60.0


def _wrap_rad(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sensor_identity(driver: str, sensor: str, profile: Any, rate_hz: float, mounting_deg: Any) -> str:
    """The identity a saved solution is kept for, when the driver gives no serial number: a
    SHA-256 of the driver's name, the sensor profile's name and figures, the sample rate and
    the ``[mounting]`` (roll, pitch, heading deg and lever arm m); the transport and its url
    are not in it (a serial device may come back under another name)."""
    prof = profile.model_dump(mode="json") if hasattr(profile, "model_dump") else profile
    canon = json.dumps(
        {
            "driver": driver,
            "sensor": sensor,
            "profile": prof,
            "rate_hz": float(rate_hz),
            "mounting": mounting_deg,
        },
        sort_keys=True,
        separators=(",", ":"),
        default=str,
    )
    return "config-sha256:" + hashlib.sha256(canon.encode("utf-8")).hexdigest()


def grown_sigma_rad(sigma_rad: float, bias_instability_rad_s: float, age_s: float) -> float:
    """The saved heading's 1-sigma (rad) after ``age_s`` off: the saved one and a gyro's bias
    instability integrated over the outage, in quadrature."""
    return math.hypot(sigma_rad, bias_instability_rad_s * max(0.0, age_s))


@dataclass(frozen=True)
class SavedSolution:
    """The last good solution (module docstring). ``q_nb``: body FRD -> NED, scalar first, in
    the IMU's axes; sigmas rad; biases NED, rad/s and m/s^2 (None: not observed); site deg /
    m; ``data_t_s`` the sample's data time, ``data_time_absolute`` whether that clock is UNIX
    time; ``wall_utc_s`` UNIX time of the save (None: unknown)."""

    q_nb: tuple[float, float, float, float]
    heading_sigma_rad: float
    tilt_sigma_rad: float
    gyro_bias_ned_rad_s: tuple[float | None, float | None, float | None]
    accel_bias_ned_mps2: tuple[float | None, float | None, float | None]
    latitude_deg: float
    longitude_deg: float
    height_m: float
    data_t_s: float
    data_time_absolute: bool
    wall_utc_s: float | None
    identity: str
    method_used: str | None = None

    @property
    def C_nb(self) -> np.ndarray:
        """Body FRD -> NED."""
        return quat_to_dcm(np.asarray(self.q_nb, dtype=float)[None])[0]

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, heading) rad."""
        return euler_from_dcm_bn(self.C_nb.T)

    @classmethod
    def from_attitude(
        cls,
        C_nb: np.ndarray,
        heading_sigma_rad: float,
        tilt_sigma_rad: float,
        gyro_bias_ned_dph: Any,
        accel_bias_ned_ug: Any,
        site: Site,
        data_t_s: float,
        wall_utc_s: float | None,
        identity: str,
        method_used: str | None = None,
    ) -> SavedSolution:
        """From the pipeline's solution (biases as :class:`~gyroservice.aligners.base.Solution`
        has them: deg/h and ug, NED)."""

        def conv(vals: Any, k: float) -> tuple[float | None, float | None, float | None]:
            v = list(vals) if vals is not None else [None, None, None]
            out = [None if x is None else float(x) * k for x in v[:3]]
            return (out[0], out[1], out[2])

        return cls(
            q_nb=quat_from_dcm(np.asarray(C_nb, dtype=float)),
            heading_sigma_rad=float(heading_sigma_rad),
            tilt_sigma_rad=float(tilt_sigma_rad),
            gyro_bias_ned_rad_s=conv(gyro_bias_ned_dph, RAD_PER_DEG / 3600.0),
            accel_bias_ned_mps2=conv(accel_bias_ned_ug, 9.80665e-6),
            latitude_deg=math.degrees(site.latitude_rad),
            longitude_deg=math.degrees(site.longitude_rad),
            height_m=float(site.height_m),
            data_t_s=float(data_t_s),
            data_time_absolute=is_absolute_time(data_t_s),
            wall_utc_s=None if wall_utc_s is None else float(wall_utc_s),
            identity=identity,
            method_used=method_used,
        )

    def to_payload(self) -> dict[str, Any]:
        """The state file's payload (:func:`gyroservice.state_file.write_state`)."""
        return {
            "attitude_q_nb": list(self.q_nb),
            "heading_sigma_rad": self.heading_sigma_rad,
            "tilt_sigma_rad": self.tilt_sigma_rad,
            "gyro_bias_ned_rad_s": list(self.gyro_bias_ned_rad_s),
            "accel_bias_ned_mps2": list(self.accel_bias_ned_mps2),
            "position": {
                "latitude_deg": self.latitude_deg,
                "longitude_deg": self.longitude_deg,
                "height_m": self.height_m,
            },
            "data_t_s": self.data_t_s,
            "data_time_absolute": self.data_time_absolute,
            "wall_utc_s": self.wall_utc_s,
            "identity": self.identity,
            "method_used": self.method_used,
        }

    @classmethod
    def from_payload(cls, p: dict[str, Any]) -> SavedSolution:
        """Validate a payload; ValueError naming the first field that is wrong."""

        def num(v: Any, name: str, *, lo: float = -math.inf, hi: float = math.inf) -> float:
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or not lo <= v <= hi
            ):
                raise ValueError(f"{name} is not a number in [{lo:g}, {hi:g}] ({v!r})")
            return float(v)

        def vec(v: Any, name: str, n: int, *, nullable: bool) -> list[Any]:
            if not isinstance(v, list) or len(v) != n:
                raise ValueError(f"{name} is not a list of {n}")
            return [None if (x is None and nullable) else num(x, name) for x in v]

        try:
            q = vec(p.get("attitude_q_nb"), "attitude_q_nb", 4, nullable=False)
            nq = math.sqrt(sum(x * x for x in q))
            if abs(nq - 1.0) > 1e-6:
                raise ValueError(f"attitude_q_nb is not a unit quaternion (norm {nq!r})")
            pos = p.get("position")
            if not isinstance(pos, dict):
                raise ValueError("position is missing")
            ident = p.get("identity")
            if not isinstance(ident, str) or not ident:
                raise ValueError("identity is missing")
            method = p.get("method_used")
            absolute = p.get("data_time_absolute")
            if not isinstance(absolute, bool):
                raise ValueError("data_time_absolute is not true or false")
            wall = p.get("wall_utc_s")
            g = vec(p.get("gyro_bias_ned_rad_s"), "gyro_bias_ned_rad_s", 3, nullable=True)
            a = vec(p.get("accel_bias_ned_mps2"), "accel_bias_ned_mps2", 3, nullable=True)
            return cls(
                q_nb=(q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq),
                heading_sigma_rad=num(p.get("heading_sigma_rad"), "heading_sigma_rad", lo=0.0, hi=math.pi),
                tilt_sigma_rad=num(p.get("tilt_sigma_rad"), "tilt_sigma_rad", lo=0.0, hi=math.pi),
                gyro_bias_ned_rad_s=(g[0], g[1], g[2]),
                accel_bias_ned_mps2=(a[0], a[1], a[2]),
                latitude_deg=num(pos.get("latitude_deg"), "position.latitude_deg", lo=-90, hi=90),
                longitude_deg=num(pos.get("longitude_deg"), "position.longitude_deg", lo=-180, hi=360),
                height_m=num(pos.get("height_m"), "position.height_m", lo=-12_000, hi=50_000),
                data_t_s=num(p.get("data_t_s"), "data_t_s"),
                data_time_absolute=absolute,
                wall_utc_s=None if wall is None else num(wall, "wall_utc_s", lo=0.0),
                identity=ident,
                method_used=method if isinstance(method, str) else None,
            )
        except AttributeError:
            raise ValueError("a field has the wrong type") from None


def is_absolute_time(t_s: float) -> bool:
    """Whether a data time reads as UNIX time (after 2001-09-09): a candump log's, or a CSV
    whose ``t`` column is; the framed serial drivers count from 0."""
    return math.isfinite(t_s) and t_s >= 1e9


def site_distance_m(a_lat_deg: float, a_lon_deg: float, b_lat_deg: float, b_lon_deg: float) -> float:
    """Great-circle distance (m, spherical Earth: enough to tell another site)."""
    la, lb = math.radians(a_lat_deg), math.radians(b_lat_deg)
    dlon = math.radians(b_lon_deg - a_lon_deg)
    c = math.sin(la) * math.sin(lb) + math.cos(la) * math.cos(lb) * math.cos(dlon)
    return 6_371_000.0 * math.acos(max(-1.0, min(1.0, c)))


class HotStartVerdict(enum.Enum):
    """What :meth:`HotStart.window` says."""

    #: not decided yet: more data
    PENDING = "pending"
    #: restore (first decision) or, restored, still agrees
    AGREES = "agrees"
    #: not restored, or (restored) dropped: :attr:`HotStart.reason` says why
    REFUSED = "refused"


@dataclass
class StartInfo:
    """How this run started (module docstring): ``kind`` cold / restored / under way;
    ``first_heading_t_s`` data s from the first sample to the first heading published (None:
    none yet); ``hot_start`` the hot start's account (None: not tried)."""

    kind: str = START_COLD
    first_sample_t_s: float | None = None
    first_heading_t_s: float | None = None
    hot_start: dict[str, Any] | None = None

    def heading_at(self, t_s: float) -> None:
        """The first heading went out with the sample at data time ``t_s`` (later calls: no-op)."""
        if self.first_heading_t_s is None and self.first_sample_t_s is not None:
            self.first_heading_t_s = max(0.0, float(t_s) - self.first_sample_t_s)

    def as_dict(self) -> dict[str, Any]:
        """For the status JSON and the replay's."""
        return {
            "start": self.kind,
            "first_heading_t_s": None if self.first_heading_t_s is None else round(self.first_heading_t_s, 3),
            "hot_start": self.hot_start,
        }


@dataclass
class _Sums:
    n: int = 0
    gyro: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: the 0.1 s rate means: their count, sum and sum of squared norms (memory stays O(1))
    subs: int = 0
    sub_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sub_sq: float = 0.0
    part_n: int = 0
    part_gyro: np.ndarray = field(default_factory=lambda: np.zeros(3))


class HotStart:
    """The restore decision and the check that follows it (module docstring). ``saved``: the
    state; ``site``: the configured one; ``profile``: the sensor profile (its noise and
    repeatability figures set every bound); ``age_s``: the outage (None: unknown: refused);
    ``identity``: this run's (:func:`sensor_identity`). Fed every classifier window
    (:meth:`window`); refusals before any data are in :attr:`reason` at once."""

    def __init__(
        self,
        saved: SavedSolution,
        site: Site,
        profile: Any,
        rate_hz: float,
        *,
        age_s: float | None,
        max_age_s: float,
        identity: str,
        age_basis: str = "wall clock",
    ) -> None:
        self.saved, self.site, self.profile, self.rate_hz = saved, site, profile, float(rate_hz)
        self.age_s = age_s
        self.restored = False
        self.done = False
        self.reason: str | None = None
        self._sums = _Sums()
        self._sub_n = max(1, int(round(SUB_S * self.rate_hz)))
        self.sigma_rad = saved.heading_sigma_rad
        self.last: dict[str, float] = {}
        self.account: dict[str, Any] = {
            "age_s": None if age_s is None else round(age_s, 3),
            "age_basis": age_basis,
        }
        problem = self._before_data(age_s, max_age_s, identity)
        if problem is not None:
            self._refuse(problem)

    # ---------------------------------------------------------------- before any data
    def _before_data(self, age_s: float | None, max_age_s: float, identity: str) -> str | None:
        s, prof = self.saved, self.profile
        if s.identity != identity:
            return "saved for another sensor or configuration (identity differs)"
        d_m = site_distance_m(
            s.latitude_deg, s.longitude_deg, self.site.latitude_deg, math.degrees(self.site.longitude_rad)
        )
        if d_m > MAX_SITE_DISTANCE_M:
            return f"saved {d_m / 1000:.1f} km from the configured site"
        if prof is None:
            return "no sensor profile to judge the noise by"
        if age_s is None:
            return "its age is unknown (the data clock is not absolute time)"
        if age_s < -FUTURE_TOLERANCE_S:
            return f"dated {-age_s:.0f} s in the future"
        age = max(0.0, age_s)
        self.age_s = age
        if age > max_age_s:
            return f"{age:.0f} s old, over hot_start_max_age_s ({max_age_s:g} s)"
        self.sigma_rad = grown_sigma_rad(s.heading_sigma_rad, float(prof.gyro_bias_instability_rad_s), age)
        self.account["heading_sigma_grown_deg"] = round(self.sigma_rad * DEG_PER_RAD, 7)
        if self.sigma_rad * DEG_PER_RAD > MAX_RESTORED_SIGMA_DEG:
            return (
                f"its heading sigma grown for {age:.0f} s off is {self.sigma_rad * DEG_PER_RAD:.2f} deg, "
                f"over {MAX_RESTORED_SIGMA_DEG:g} deg"
            )
        return None

    def _refuse(self, reason: str) -> None:
        self.reason = reason
        self.done = True
        self.account["outcome"] = "dropped" if self.restored else "not restored"
        self.account["reason"] = reason

    def finish(self, outcome: str, reason: str | None = None) -> None:
        """The check ends: the alignment confirmed or replaced it, or motion ended it."""
        if self.done:
            return
        self.done = True
        self.account["outcome"] = outcome
        if reason is not None:
            self.account["reason"] = reason

    # ---------------------------------------------------------------- data
    def window(self, block: ImuBlock, moving_reason: str | None = None) -> HotStartVerdict:
        """One classifier window (``moving_reason``: the classifier's, when it calls the window
        moving). Before the restore: PENDING, AGREES (restore now) or REFUSED; restored:
        AGREES or REFUSED (drop it)."""
        if self.done:
            return HotStartVerdict.REFUSED
        if moving_reason is not None:
            self._refuse(f"the base is moving ({moving_reason})")
            return HotStartVerdict.REFUSED
        self._add(block)
        su = self._sums
        t_s = su.n / self.rate_hz
        if t_s < CHECK_S - 0.5 / self.rate_hz:
            return HotStartVerdict.PENDING
        problem, decidable = self._check()
        if problem is not None:
            self._refuse(problem)
            return HotStartVerdict.REFUSED
        if not decidable:
            if t_s >= MAX_CHECK_S or self.restored:
                self._refuse(
                    f"the checks cannot exclude a {TURN_TO_EXCLUDE_DEG:g} deg turn or a "
                    f"{TILT_TO_EXCLUDE_DEG:g} deg tilt in {t_s:.0f} s of data"
                )
                return HotStartVerdict.REFUSED
            return HotStartVerdict.PENDING
        if not self.restored:
            self.restored = True
            self.account.update(outcome="restored", decided_after_s=round(t_s, 3))
        return HotStartVerdict.AGREES

    def _add(self, block: ImuBlock) -> None:
        su = self._sums
        v = block.valid
        g, a = (block.gyro_rad_s, block.accel_mps2) if v.all() else (block.gyro_rad_s[v], block.accel_mps2[v])
        su.n += len(g)
        su.gyro += g.sum(axis=0)
        su.accel += a.sum(axis=0)
        i = 0
        while i < len(g):  # 0.1 s means of the rate, across window boundaries
            take = min(self._sub_n - su.part_n, len(g) - i)
            su.part_gyro += g[i : i + take].sum(axis=0)
            su.part_n += take
            i += take
            if su.part_n == self._sub_n:
                m = su.part_gyro / su.part_n
                su.subs += 1
                su.sub_sum += m
                su.sub_sq += float(m @ m)
                su.part_n, su.part_gyro = 0, np.zeros(3)

    def _check(self) -> tuple[str | None, bool]:
        """(why the data disagrees with the saved state or None, whether the bounds are tight
        enough to decide)."""
        su, prof, s = self._sums, self.profile, self.saved
        T = su.n / self.rate_hz
        f = su.accel / su.n
        w = su.gyro / su.n
        g0 = float(np.linalg.norm(f))
        lat = self.site.latitude_rad
        W_h, W_d = OMEGA_IE_RAD_S * math.cos(lat), -OMEGA_IE_RAD_S * math.sin(lat)
        gravity = self.site.gravity_mps2
        # accelerometers: white noise over T and two turn-ons' repeatability, as a tilt (rad)
        sa = math.hypot(
            float(prof.accel_vrw_mps_sqrt_s) / math.sqrt(T),
            math.sqrt(2.0) * float(prof.accel_bias_sigma_mps2),
        )
        s_tilt = math.hypot(sa / gravity, s.tilt_sigma_rad)
        tilt_bound = K_SIGMA * s_tilt
        df_mg = abs(g0 - gravity) / 9.80665e-3
        if df_mg > K_SIGMA * sa / 9.80665e-3 + ACCEL_FLOOR_MG:
            return f"the specific force is {df_mg:.1f} mg off gravity: the unit is accelerating", True
        roll_m = math.atan2(-f[1], -f[2])
        pitch_m = math.atan2(f[0], math.hypot(f[1], f[2]))
        roll_s, pitch_s, yaw_s = s.euler_rad
        d_roll, d_pitch = _wrap_rad(roll_m - roll_s), pitch_m - pitch_s
        self.last = {"tilt_bound_deg": tilt_bound * DEG_PER_RAD}
        if max(abs(d_roll), abs(d_pitch)) > tilt_bound:
            return (
                f"tilted since the save: roll {d_roll * DEG_PER_RAD:+.3f} deg, "
                f"pitch {d_pitch * DEG_PER_RAD:+.3f} deg "
                f"(bound {tilt_bound * DEG_PER_RAD:.3f} deg)",
                True,
            )
        # gyros: the mean rate levelled with the measured tilt, the saved bias estimates off
        C_nb_s = s.C_nb
        b_n = np.array([0.0 if x is None else x for x in s.gyro_bias_ned_rad_s])
        w = w - C_nb_s.T @ b_n
        C_bL = dcm_bn_from_euler(roll_m, pitch_m, 0.0)
        wL = C_bL.T @ w
        s_noise = float(prof.gyro_arw_rad_sqrt_s) / math.sqrt(T)
        s_w = math.hypot(s_noise, math.sqrt(2.0) * float(prof.gyro_bias_sigma_rad_s))
        if su.subs >= 2:
            mean = su.sub_sum / su.subs
            var = max(0.0, su.sub_sq / su.subs - float(mean @ mean)) * su.subs / (su.subs - 1)
            scatter = math.sqrt(var / 3.0)
            limit = max(
                SCATTER_FACTOR * float(prof.gyro_arw_rad_sqrt_s) / math.sqrt(SUB_S),
                SCATTER_FLOOR_DPH * RAD_PER_DEG / 3600.0,
            )
            if scatter > limit:
                return (
                    f"rotating: the 0.1 s rate means scatter by {scatter * DEG_PER_RAD * 3600:.2f} deg/h "
                    f"(at most {limit * DEG_PER_RAD * 3600:.2f} deg/h)",
                    True,
                )
        rate_bound = K_SIGMA * math.sqrt(2.0) * s_w
        h = math.hypot(wL[0], wL[1])
        if abs(h - W_h) > rate_bound or abs(wL[2] - W_d) > K_SIGMA * s_w:
            return (
                f"rotating: horizontal rate {h * DEG_PER_RAD * 3600:.3f} deg/h "
                f"(Earth's {W_h * DEG_PER_RAD * 3600:.3f}), "
                f"vertical {wL[2] * DEG_PER_RAD * 3600:+.3f} deg/h (Earth's {W_d * DEG_PER_RAD * 3600:+.3f})",
                True,
            )
        heading_m = math.atan2(-wL[1], wL[0])
        s_psi = math.hypot(s_w / W_h, self.sigma_rad)
        bound = K_SIGMA * s_psi
        d_psi = _wrap_rad(heading_m - yaw_s)
        self.last.update(
            heading_bound_deg=bound * DEG_PER_RAD,
            heading_difference_deg=d_psi * DEG_PER_RAD,
            tilt_difference_deg=max(abs(d_roll), abs(d_pitch)) * DEG_PER_RAD,
            checked_s=T,
        )
        self.account.update({k: round(v, 4) for k, v in self.last.items()})
        decidable = (
            bound * DEG_PER_RAD <= TURN_TO_EXCLUDE_DEG / 2.0
            and tilt_bound * DEG_PER_RAD <= TILT_TO_EXCLUDE_DEG / 2.0
        )
        if decidable and abs(d_psi) > bound:
            return (
                f"turned since the save: the Earth rate gives a heading {d_psi * DEG_PER_RAD:+.2f} deg "
                f"off the saved one "
                f"(bound {bound * DEG_PER_RAD:.2f} deg)",
                True,
            )
        return None, decidable
