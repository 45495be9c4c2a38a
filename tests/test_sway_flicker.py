"""The heading variance a flicker (1/f) accelerometer drift adds to the swaying-base
filter's random-walk model (sway_model.accel_flicker_heading_var_rad2), checked against a
time-domain Monte Carlo: a drift double-integrated to position, its t^3 coefficient fitted
with the offset, rate and t^2 terms free, read as heading through g W cos(L) t^3 / 6."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.aligners.sway_model import _ramp_gains, accel_flicker_heading_var_rad2
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.sim.imu import _BiasInstability

SITE = Site.from_deg(45.0)
B_MPS2 = 10e-6 * 9.80665  # 10 ug Allan floor
DT_S = 0.5
RUNS = 400


def _heading_from_drift_rad(b_mps2: np.ndarray, T_s: float) -> float:
    """The heading a north accelerometer drift sampled at DT_S over [0, T] reads as."""
    t = np.arange(len(b_mps2)) * DT_S
    p = np.cumsum(np.cumsum(b_mps2) * DT_S) * DT_S
    c3 = np.linalg.lstsq(np.vander(t, 4, increasing=True), p, rcond=None)[0][3]
    return float(6.0 * c3 / (SITE.gravity_mps2 * OMEGA_IE_RAD_S * np.cos(SITE.latitude_rad)))


@pytest.mark.parametrize("T_s", [120.0, 300.0])
def test_flicker_heading_sigma_matches_monte_carlo(T_s: float) -> None:
    rng = np.random.default_rng(7)
    n = int(T_s / DT_S) + 1
    psi = [
        _heading_from_drift_rad(_BiasInstability(B_MPS2, DT_S, rng).block(n)[:, 0], T_s) for _ in range(RUNS)
    ]
    mc = float(np.std(psi))
    model = float(np.sqrt(accel_flicker_heading_var_rad2(B_MPS2, 0.0, SITE, T_s)))
    assert model == pytest.approx(mc, rel=0.15)


@pytest.mark.parametrize("T_s", [120.0, 300.0])
def test_random_walk_part_matches_monte_carlo(T_s: float) -> None:
    rng = np.random.default_rng(11)
    q = B_MPS2**2 / 60.0  # the filter's walk for a 10 ug instability
    n = int(T_s / DT_S) + 1
    psi = [
        _heading_from_drift_rad(np.cumsum(rng.normal(0.0, np.sqrt(q * DT_S), n)), T_s) for _ in range(RUNS)
    ]
    _, lambda2 = _ramp_gains()
    w_h = OMEGA_IE_RAD_S * np.cos(SITE.latitude_rad)
    model = 6.0 * np.sqrt(lambda2 * q / T_s) / (SITE.gravity_mps2 * w_h)
    assert model == pytest.approx(float(np.std(psi)), rel=0.15)


def test_excess_over_the_walk_shrinks_with_the_window_and_is_never_negative() -> None:
    q = B_MPS2**2 / 60.0
    v = [accel_flicker_heading_var_rad2(B_MPS2, np.sqrt(q), SITE, T) for T in (60.0, 120.0, 300.0, 1000.0)]
    assert v[0] > v[1] > v[2] >= 0.0
    assert v[3] == 0.0  # the walk carries more than the flicker on long windows: nothing added
    assert accel_flicker_heading_var_rad2(0.0, 0.0, SITE, 120.0) == 0.0
    assert accel_flicker_heading_var_rad2(B_MPS2, 0.0, SITE, 0.0) == 0.0
