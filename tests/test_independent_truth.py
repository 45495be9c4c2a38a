"""The physics against a truth this project did not write: pyins (PyPI ``python-ins``),
its own WGS84 Earth model and its own IMU generator.

The project's simulator and its aligners share ``gyroservice.earth``: a wrong constant
there cancels out of every self-generated test. Here the constants are pinned to pyins'
and to NIMA TR8350.2, and the aligners' bias estimates and site checks are run on data
pyins generates for a static pose, so a wrong Earth rate or gravity fails the suite.
"""

import numpy as np
import pytest

pyins_earth = pytest.importorskip("pyins.earth")
pyins_sim = pytest.importorskip("pyins.sim")

from gyroservice import earth
from gyroservice.aligners.base import make_aligner
from gyroservice.aligners.coarse import consistency_check
from gyroservice.attitude import dcm_bn_from_euler
from gyroservice.earth import Site
from gyroservice.samples import ImuBlock

DPH = np.pi / 180 / 3600
UG = 9.80665e-6


# ------------------------------------------------------------------ constants
def test_wgs84_defining_constants_match_pyins():
    assert earth.OMEGA_IE_RAD_S == pytest.approx(pyins_earth.RATE, rel=1e-12)
    assert earth.A_M == pytest.approx(pyins_earth.A, rel=1e-15)
    assert earth.E2 == pytest.approx(pyins_earth.E2, rel=1e-10)
    assert earth.GAMMA_E_MPS2 == pytest.approx(pyins_earth.GE, rel=1e-12)
    assert earth.GAMMA_P_MPS2 == pytest.approx(pyins_earth.GP, rel=1e-12)
    assert earth.K_SOMIGLIANA == pytest.approx(pyins_earth.F, rel=1e-9)  # pyins' name for Somigliana's k


def test_wgs84_constants_match_nima_tr8350_2():
    """Values as printed in NIMA TR8350.2 (3rd ed., tables 3.1-3.3); m = W^2 a^2 b / GM ties
    the Earth rate, the axes and GM together, so any one of them wrong breaks it."""
    assert 1.0 / earth.F == pytest.approx(298.257223563, rel=1e-12)
    assert earth.GM_M3_S2 == pytest.approx(3.986004418e14, rel=1e-12)
    assert earth.B_M == pytest.approx(6356752.3142, abs=1e-4)
    assert earth.E2 == pytest.approx(6.69437999014e-3, rel=1e-11)
    assert earth.M_GEOD == pytest.approx(0.00344978650684, rel=1e-10)
    assert earth.K_SOMIGLIANA == pytest.approx(0.00193185265241, abs=1e-11)  # from the 10-digit gammas
    assert earth.G0_MPS2 == 9.80665


@pytest.mark.parametrize("lat_deg", [-70.0, -20.0, 0.0, 33.3, 45.0, 89.0])
def test_gravity_rate_and_radii_match_pyins(lat_deg):
    lat = np.radians(lat_deg)
    assert earth.normal_gravity_mps2(lat) == pytest.approx(float(pyins_earth.gravity(lat_deg, 0.0)), abs=1e-9)
    assert np.allclose(earth.earth_rate_ned_rad_s(lat), pyins_earth.rate_n(lat_deg), rtol=0, atol=1e-17)
    rn, re = earth.radii_m(lat)
    rn_ref, re_ref, _ = pyins_earth.principal_radii(lat_deg, 0.0)
    assert rn == pytest.approx(rn_ref, rel=1e-12) and re == pytest.approx(re_ref, rel=1e-12)


def test_gravity_height_term_agrees_with_pyins_to_its_linear_order():
    """pyins keeps only -2h/a; the second-order terms add f + m - 2 f sin^2 L (~0.7 %) of it."""
    for lat_deg in (10.0, 60.0):
        lat = np.radians(lat_deg)
        d_ours = earth.normal_gravity_mps2(lat, 1000.0) - earth.normal_gravity_mps2(lat)
        d_ref = float(pyins_earth.gravity(lat_deg, 1000.0) - pyins_earth.gravity(lat_deg, 0.0))
        assert d_ours == pytest.approx(d_ref, rel=0.01)


# ------------------------------------------------------------------ aligners on pyins data
def pyins_static_block(
    lat_deg,
    rph_deg,
    gyro_bias_b_rad_s,
    accel_bias_b_mps2,
    duration_s=60.0,
    rate_hz=100.0,
    arw=0.0,
    vrw=0.0,
    seed=0,
):
    """pyins' IMU output for a unit standing still (its Earth model and mechanisation), plus
    constant body-frame biases and optional white noise."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    n = len(t)
    _, imu = pyins_sim.generate_imu(t, np.tile([lat_deg, 0.0, 0.0], (n, 1)), np.tile(rph_deg, (n, 1)))
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy() + gyro_bias_b_rad_s
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy() + accel_bias_b_mps2
    rng = np.random.default_rng(seed)
    g = g + rng.normal(0.0, arw * np.sqrt(rate_hz), g.shape)
    a = a + rng.normal(0.0, vrw * np.sqrt(rate_hz), a.shape)
    return ImuBlock(t, g, a, np.ones(n, dtype=bool))


CASES = [(45.0, (2.0, -3.0, 77.0)), (-30.0, (-10.0, 5.0, 200.0)), (60.0, (0.5, 20.0, 310.0))]


@pytest.mark.parametrize("lat_deg,rph_deg", CASES)
@pytest.mark.parametrize("method", ["differential", "fine"])
def test_observable_bias_estimates_match_pyins_truth(method, lat_deg, rph_deg):
    """Gyro biases anywhere, the accelerometer bias along the true down axis (so the level is
    exact and no Earth rate leaks through the tilt): the N and D gyro and the D accelerometer
    estimates must be pyins' truth. A 4 % wrong Earth rate moves the N estimate by ~0.4 deg/h."""
    C_bn = dcm_bn_from_euler(*np.radians(rph_deg))
    gyro_bias_b = np.array([0.03, -0.02, 0.05]) * DPH
    accel_bias_b = C_bn @ np.array([0.0, 0.0, 120.0 * UG])
    block = pyins_static_block(lat_deg, rph_deg, gyro_bias_b, accel_bias_b)
    al = make_aligner(method, Site.from_deg(lat_deg))
    al.update(block)
    sol = al.solution()
    eps_ned_dph = C_bn.T @ gyro_bias_b / DPH
    assert sol.gyro_bias_ned_dph[0] == pytest.approx(eps_ned_dph[0], abs=2e-4)
    assert sol.gyro_bias_ned_dph[2] == pytest.approx(eps_ned_dph[2], abs=2e-4)
    assert sol.accel_bias_ned_ug[2] == pytest.approx(120.0, abs=0.05)


@pytest.mark.parametrize("lat_deg,rph_deg", CASES)
def test_heading_error_is_the_one_position_floor_with_pyins_earth_rate(lat_deg, rph_deg):
    """phi_D = -eps_E / (W cos L) + nab_E tan L / g, with pyins' W and gravity, for every
    single-position method (fine's sigma and bias terms use the project's model)."""
    C_bn = dcm_bn_from_euler(*np.radians(rph_deg))
    eps_ned = np.array([0.0, 0.01, 0.0]) * DPH
    nab_ned = np.array([0.0, 40.0, 0.0]) * UG
    block = pyins_static_block(lat_deg, rph_deg, C_bn @ eps_ned, C_bn @ nab_ned)
    lat = np.radians(lat_deg)
    g = float(pyins_earth.gravity(lat_deg, 0.0))
    expected = -eps_ned[1] / (pyins_earth.RATE * np.cos(lat)) + nab_ned[1] * np.tan(lat) / g
    for method in ("coarse", "differential", "fine"):
        al = make_aligner(method, Site.from_deg(lat_deg))
        al.update(block)
        err = al.solution().error_ned_rad(C_bn)[2]
        assert err == pytest.approx(expected, rel=2e-3), method


@pytest.mark.parametrize("lat_deg,rph_deg", CASES)
def test_site_consistency_check_on_pyins_data(lat_deg, rph_deg):
    """The latitude the Earth rate's elevation implies and the gravity the accelerometers
    measure are pyins'; a site 3 deg off in latitude is flagged, the right one is not."""
    C_bn = dcm_bn_from_euler(*np.radians(rph_deg))
    block = pyins_static_block(
        lat_deg, rph_deg, np.zeros(3), np.zeros(3), arw=np.radians(0.001) / 60, vrw=1e-4, seed=3
    )
    for method in ("coarse", "fine"):
        al = make_aligner(method, Site.from_deg(lat_deg))
        al.update(block)
        c = al.solution().details["consistency"]
        assert 0 < c["latitude_sigma_deg"] < 0.05, method
        assert abs(c["latitude_implied_deg"] - lat_deg) < 4 * c["latitude_sigma_deg"], method
        assert c["gravity_measured_mps2"] == pytest.approx(float(pyins_earth.gravity(lat_deg, 0.0)), abs=2e-5)
        assert c["latitude_consistent"] and c["gravity_consistent"], method
    w = block.gyro_rad_s.mean(axis=0)
    f = block.accel_mps2.mean(axis=0)
    cov = np.diag([1e-14] * 3 + [1e-10] * 3)
    wrong = consistency_check(C_bn, w, f, Site.from_deg(lat_deg + 3.0), cov)
    assert not wrong["latitude_consistent"]
    assert consistency_check(C_bn, w, f, Site.from_deg(lat_deg), cov)["latitude_consistent"]
