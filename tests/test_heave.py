"""The heave filter (gyroservice.engine.heave) against python-ins truth: a hull rolling and
pitching on a swell, the output reference point 5 m from the IMU, FOG-class noise with a
low-passed part and a bias ramp. Truth: the reference point's heave (up), surge and sway;
the IMU's trajectory is the reference point's minus the rotated lever arm, and python-ins
makes the IMU's data from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.earth import Site
from gyroservice.engine.heave import (
    SETTLE_RESIDUE,
    TOLERANCE,
    HeaveFilter,
    HeaveOptions,
    design,
    high_pass_corner_rad_s,
    settle_time_s,
)
from gyroservice.engine.mounting import Mounting
from tests.helpers.heave_truth import ARM_V_M, LAT_DEG, LON_DEG, RATE, hull, swell


def run(g, a, C, arm=ARM_V_M, block=37, options=None, v_ned_mps=None):
    """The filter over the data in blocks of ``block`` samples, each anchored on the truth's
    attitude before it (the engine's anchor), with the velocity ``v_ned_mps`` at each
    block's start when given; the concatenated outputs."""
    hf = HeaveFilter(
        RATE,
        options or HeaveOptions(),
        Mounting.from_deg(0.0, 0.0, 0.0, arm),
        Site.from_deg(LAT_DEG, LON_DEG),
    )
    out = [
        hf.process(a[i : i + block], g[i : i + block], C[i], None if v_ned_mps is None else v_ned_mps[i])
        for i in range(0, len(a), block)
    ]
    keys = ("heave_m", "heave_rate_mps", "surge_m", "sway_m", "settled")
    return hf, {k: np.concatenate([getattr(m, k) for m in out]) for k in keys}


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def bound_m(truth_m: np.ndarray) -> float:
    """5 cm or 5 % of the motion, whichever is larger, both RMS (as motion sensors state
    their heave accuracy)."""
    return max(0.05, 0.05 * rms(truth_m))


def test_the_design_holds_its_error_at_the_band_edge_and_settles_when_it_says():
    a = high_pass_corner_rad_s(25.0)
    s = 1j * 2 * np.pi / 25.0
    assert abs((6 * a * a * s * s + 4 * a**3 * s + a**4) / (s + a) ** 4) == pytest.approx(TOLERANCE, rel=1e-6)
    d = design(RATE, HeaveOptions())
    x = d.settle_s * d.a_rad_s
    assert math.exp(-x) * (1 + x + x * x / 2 + x**3 / 6) == pytest.approx(SETTLE_RESIDUE, rel=0.05)
    assert settle_time_s(2 * a) == pytest.approx(d.settle_s / 2, rel=1e-3)
    # a shorter band settles sooner; a bad band is refused
    assert design(RATE, HeaveOptions(2.0, 15.0)).settle_s < d.settle_s
    with pytest.raises(ValueError, match="period_min_s < period_max_s"):
        HeaveOptions(10.0, 5.0)


def test_random_swell_at_the_reference_point_within_5_cm_or_5_percent():
    rng = np.random.default_rng(11)
    seeds = rng.integers(0, 2**31, 2)
    phases = np.random.default_rng(int(seeds[0]))
    t_grid = np.arange(0, 1500.0 * RATE + 1) / RATE
    h = swell(phases, t_grid, 0.6, (5.0, 20.0))
    t, truth, g, a, C = hull(1500.0, lambda tt: np.interp(tt, t_grid, h), seed=int(seeds[1]))
    hf, out = run(g, a, C)
    after = t > hf.settle_s
    assert not out["settled"][~after].any() and out["settled"][after].all()
    err = out["heave_m"][after] - truth["heave_m"][after]
    assert rms(err) < bound_m(truth["heave_m"][after])
    rate_err = out["heave_rate_mps"][after] - truth["rate_mps"][after]
    assert rms(rate_err) < max(0.05, 0.05 * rms(truth["rate_mps"][after]))
    # the lever arm matters here: the heave of the IMU itself is off by more than the bound
    _, at_imu = run(g, a, C, arm=(0.0, 0.0, 0.0))
    assert rms(at_imu["heave_m"][after] - truth["heave_m"][after]) > bound_m(truth["heave_m"][after])


@pytest.mark.parametrize("period_s", [5.0, 10.0, 20.0])
def test_sinusoidal_heave_surge_and_sway(period_s):
    t, truth, g, a, C = hull(
        1300.0,
        lambda tt: 1.5 * np.sin(2 * np.pi * tt / period_s + 0.3),
        lambda tt: 0.8 * np.sin(2 * np.pi * tt / (period_s * 1.3) + 1.1),
        lambda tt: 0.6 * np.sin(2 * np.pi * tt / (period_s * 0.9) + 2.0),
        seed=int(period_s),
    )
    hf, out = run(g, a, C)
    after = t > hf.settle_s
    for key in ("heave_m", "surge_m", "sway_m"):
        err = out[key][after] - truth[key][after]
        assert rms(err) < bound_m(truth[key][after]), key


def test_the_block_split_does_not_change_the_numbers():
    _t, _truth, g, a, C = hull(200.0, lambda tt: np.sin(2 * np.pi * tt / 8.0))
    _, one = run(g, a, C, block=len(a))
    _, many = run(g, a, C, block=7)
    np.testing.assert_allclose(
        many["heave_m"], one["heave_m"], rtol=0, atol=1e-4
    )  # anchors at other samples: 0.1 mm


def test_under_way_through_a_turn_the_coriolis_term_of_the_velocity_keeps_the_heave():
    """5 m/s east, then a 180 deg turn over 60 s to the west: the vertical Coriolis (Eotvos)
    acceleration changes by 2 w_ie cos(lat) 10 m/s ~ 1e-3 m/s^2, which the band-pass turns
    into a metre-sized transient unless the velocity is given."""
    t, truth, g, a, C = hull(
        1300.0,
        lambda tt: 0.8 * np.sin(2 * np.pi * tt / 9.0 + 0.4),
        seed=4,
        heading_deg=90.0,
        speed_mps=5.0,
        turn_deg=lambda tt: 180.0 * np.clip((tt - 800.0) / 60.0, 0.0, 1.0),
    )
    hf, out = run(g, a, C, v_ned_mps=truth["v_ned_mps"])
    after = t > hf.settle_s
    bound = bound_m(truth["heave_m"][after])
    assert rms(out["heave_m"][after] - truth["heave_m"][after]) < bound
    _, blind = run(g, a, C)
    assert rms(blind["heave_m"][after] - truth["heave_m"][after]) > bound
