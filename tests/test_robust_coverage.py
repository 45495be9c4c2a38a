"""R-ROBUST-SIGMA: the heading sigma comes from the noise actually there. CI-sized Monte Carlo
(40 runs of 60 s at 100 Hz per case; the full-size tables are docs/reports/coverage-noise.md, made by
benchmarks/coverage_noise.py) on data from tests/helpers/imu_errors.py (pyins truth + errors):

- noise only (no sensor profile, no bias): the sigma's noise part is the bound
  ARW / (W cos L sqrt T) within 0.8-1.25 on white, low-passed (2 Hz at 100 Hz, 5 Hz at
  1 kHz) and quantised (with and without carry) data, where the per-sample variance was 4x
  too small (low-passed) and up to 18x too big (quantised with carry); coverage and
  error/sigma RMS are in the band a CI-sized sample can check;
- a bias ramp of 0.01 deg/h per minute: with the fog100 profile (turn-on biases drawn from
  it) the sigma holds at 60 and 120 s; without a profile at 300 s the ramp is seen and
  enters the sigma.
"""

import numpy as np
import pytest

from gyroservice.config.profiles import load_sensor_profile
from tests.helpers.imu_errors import (
    DPH,
    FOG_ARW_RAD_SQRT_S,
    KVH_ARW_RAD_SQRT_S,
    KVH_VRW_MPS_SQRT_S,
    UG,
    heading_sigma_bound_rad,
    make_case,
)
from tests.helpers.robust_common import coverage, run

RUNS = 40
KVH = dict(arw=KVH_ARW_RAD_SQRT_S, vrw=KVH_VRW_MPS_SQRT_S)
CASES = {
    "white": dict(noise="white"),
    "lowpass-2Hz@100Hz": dict(noise="lowpass"),
    # KVH 1750 noise at its 1 kHz with the (assumed) 2^-20 rad LSB: one sample's rounding is
    # 2.5x its white noise; with carry the rounding telescopes out of the mean
    "quant-carry-kvh@1kHz": dict(noise="quant-carry", rate_hz=1000.0, **KVH),
    # without carry the rounding must be dithered by the noise (else it is a bias no data can
    # show): KVH 1750 noise at 100 Hz, an LSB of 2^-21 rad (0.7 sample sigma)
    "quant-no-carry": dict(noise="quant", lsb_rad=2.0**-21, **KVH),
}


def _mc(runs, method="coarse", profile=None, draw_bias=False, duration_s=60.0, **kw):
    ratios, sig = [], []
    for k in range(runs):
        rng = np.random.default_rng(1000 + k)
        extra = {}
        if draw_bias:
            extra["gyro_bias_rad_s"] = rng.standard_normal(3) * np.hypot(0.02, 0.005) * DPH
            extra["accel_bias_mps2"] = rng.standard_normal(3) * np.hypot(50.0, 10.0) * UG
        case = make_case(rng, duration_s=duration_s, **extra, **kw)
        e, s, _ = run(method, case, profile=profile)
        ratios.append(e / s)
        sig.append(s)
    return (*coverage(ratios), float(np.mean(sig)))


@pytest.mark.parametrize("name", sorted(CASES))
def test_sigma_is_the_noise_bound_and_holds(name):
    kw = CASES[name]
    cov, rms, sig = _mc(RUNS, **kw)
    bound = heading_sigma_bound_rad(kw.get("arw", FOG_ARW_RAD_SQRT_S), 45.0, 60.0)
    assert 0.8 < sig / bound < 1.25, f"{name}: sigma/bound {sig / bound:.2f}"
    assert cov >= 0.85 and 0.75 < rms < 1.3, f"{name}: coverage {cov:.3f}, rms {rms:.2f}"


def test_quantised_far_below_the_lsb_is_conservative():
    """fog100 noise (0.03 LSB per sample at 100 Hz), carry: the per-sample variance made the
    sigma ~9x too big; the batch means' quantisation term brings it to within 1.6x (the
    term is not always separable from 60 batches; the sigma then errs on the safe side)."""
    cov, rms, sig = _mc(RUNS, noise="quant-carry")
    assert 0.8 < sig / heading_sigma_bound_rad(FOG_ARW_RAD_SQRT_S, 45.0, 60.0) < 1.6
    assert cov >= 0.85 and 0.6 < rms < 1.3


def test_sigma_holds_on_low_passed_data_at_1khz():
    kw = dict(noise="lowpass", rate_hz=1000.0, **KVH)
    cov, rms, sig = _mc(20, **kw)
    assert 0.8 < sig / heading_sigma_bound_rad(KVH_ARW_RAD_SQRT_S, 45.0, 60.0) < 1.25
    assert cov >= 0.8 and 0.7 < rms < 1.35


@pytest.mark.parametrize("method", ["coarse-direct", "differential", "fine"])
def test_other_static_methods_on_low_passed_data(method):
    cov, rms, _ = _mc(RUNS, method=method, noise="lowpass")
    assert cov >= 0.85 and 0.75 < rms < 1.3


RAMP = np.array([1.0, -0.6, 0.8]) * 0.01 * DPH / 60.0  # 0.01 deg/h per minute, body axes


@pytest.mark.parametrize("duration_s", [60.0, 120.0])
def test_ramp_with_the_profile(duration_s):
    prof = load_sensor_profile("fog100")
    cov, rms, _ = _mc(RUNS, profile=prof, draw_bias=True, duration_s=duration_s, ramp_gyro_rad_s2=RAMP)
    assert cov >= 0.85 and 0.7 < rms < 1.3


def test_a_ramp_the_window_sees_enters_the_sigma():
    cov, rms, _ = _mc(15, duration_s=300.0, ramp_gyro_rad_s2=RAMP)
    assert cov >= 0.85 and 0.7 < rms < 1.3
    case = make_case(np.random.default_rng(0), duration_s=300.0, ramp_gyro_rad_s2=RAMP)
    sol = run("coarse", case)[2]
    assert sol.details["means"]["drift_in_sigma"][:3] == [True] * 3
    fitted = np.array(sol.details["means"]["drift_gyro_dph_per_h"]) * DPH / 3600.0
    assert np.allclose(fitted, RAMP, atol=0.3 * np.abs(RAMP).max())
