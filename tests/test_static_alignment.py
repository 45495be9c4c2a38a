"""Static alignment: the Earth model, the attitude conventions, the single-position aligners
(coarse, differential, fine) on the simulator's paper scenarios."""

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from gyroservice.aligners.base import make_aligner
from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler, euler_from_dcm_bn
from gyroservice.earth import OMEGA_IE_RAD_S, Site, normal_gravity_mps2
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, effective_errors_ned, measure, paper_scenario, simulate_static

ALL = [
    ("coarse", {}),
    ("coarse-direct", {}),
    ("differential", {}),
    ("differential", {"coarse": "direct"}),
    ("fine", {}),
]
DPH = np.pi / 180 / 3600


def run(method, opts, pose, errors, duration_s=120.0, rate_hz=100.0, seed=0, block_s=7.3, profile=None):
    a = make_aligner(method, pose.site, profile, **opts)
    for b in simulate_static(pose, errors, rate_hz, duration_s, seed=seed, block_s=block_s):
        a.update(b)
    return a.solution()


def test_normal_gravity_wgs84_values():
    assert normal_gravity_mps2(0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert normal_gravity_mps2(np.pi / 2) == pytest.approx(9.8321849378, abs=1e-9)
    grad = (normal_gravity_mps2(0.8, 1000.0) - normal_gravity_mps2(0.8, 0.0)) / 1000.0
    assert grad == pytest.approx(-3.086e-6, rel=0.01)


def test_dcm_matches_scipy_zyx_and_round_trips():
    for r, p, y in [(0.3, -0.2, 1.0), (-2.5, 1.2, 5.9), (0.1, np.radians(85), 2.0)]:
        C = dcm_bn_from_euler(r, p, y)
        ref = Rotation.from_euler("ZYX", [y, p, r]).as_matrix().T
        assert np.allclose(C, ref, atol=1e-14)
        assert np.allclose(euler_from_dcm_bn(C), (r, p, y % (2 * np.pi)), atol=1e-12)


def test_attitude_error_down_component_is_heading_error_at_any_pitch():
    for pitch in (0.0, np.radians(60), np.radians(85)):
        C = dcm_bn_from_euler(0.4, pitch, 1.0)
        C_est = dcm_bn_from_euler(0.4, pitch, 1.0 + 1e-4)
        assert np.allclose(attitude_error_ned(C_est, C), [0, 0, 1e-4], atol=1e-10)


@pytest.mark.parametrize("number", [1, 9, 23, 33])  # 9, 23, 33: pitch 83.8, -82.7, -85.4 deg
@pytest.mark.parametrize("method,opts", ALL)
def test_error_free_data_gives_truth(number, method, opts):
    sc = paper_scenario(number)
    sol = run(method, opts, sc.pose, ImuErrors(), duration_s=30.0)
    assert np.abs(sol.error_ned_rad(sc.pose.C_bn)).max() < 1e-9


def _data_defined_triad(pose, errors):
    """The attitude the biased means define with gravity primary, built independently with
    scipy's align_vectors (specific force exact, Earth rate in the north-down plane)."""
    w_b, f_b = pose.truth_body()
    wm, fm = measure(w_b[None], f_b[None], errors)
    site = pose.site
    f_n = np.array([0, 0, -1.0])
    w_n = site.earth_rate_ned_rad_s / OMEGA_IE_RAD_S
    rot, _ = Rotation.align_vectors(
        [f_n, w_n], [fm[0] / np.linalg.norm(fm[0]), wm[0] / np.linalg.norm(wm[0])], weights=[np.inf, 1.0]
    )
    return rot.as_matrix().T  # align_vectors gives C_nb


def _data_defined_direct(pose, errors):
    w_b, f_b = pose.truth_body()
    wm, fm = measure(w_b[None], f_b[None], errors)
    site = pose.site
    f_n = np.array([0, 0, -site.gravity_mps2])
    w_n = site.earth_rate_ned_rad_s
    Vb = np.column_stack([fm[0], wm[0], np.cross(fm[0], wm[0])])
    Vn = np.column_stack([f_n, w_n, np.cross(f_n, w_n)])
    return polar(Vb @ np.linalg.inv(Vn))[0]


@pytest.mark.parametrize("number", [1, 7, 33, 45])
@pytest.mark.parametrize("method,opts", ALL)
def test_noise_free_biased_data_gives_the_attitude_the_data_define(number, method, opts):
    sc = paper_scenario(number)
    direct = method == "coarse-direct" or opts.get("coarse") == "direct"
    expected = _data_defined_direct(sc.pose, sc.errors) if direct else _data_defined_triad(sc.pose, sc.errors)
    sol = run(method, opts, sc.pose, sc.errors, duration_s=120.0)
    assert np.abs(attitude_error_ned(sol.C_bn, expected)).max() < 1e-6
    # and the biases really moved it away from the truth, so the check has teeth
    assert np.abs(sol.error_ned_rad(sc.pose.C_bn)).max() > 1e-5


def test_differential_biases_match_n_frame_projections_exactly_when_level_is_exact():
    """Gyro errors anywhere, accelerometer error only along the true down axis: the
    stage-1 frame is the true frame, so eq. (23)/(25)-(27) must return the simulator's
    N-frame projections."""
    pose = Pose(Site.from_deg(37.0, 10.0, 500.0), 0.3, -0.5, 2.0)
    C = pose.C_bn
    errors = ImuErrors(
        gyro_bias_rad_s=np.array([0.012, -0.007, 0.009]) * DPH,
        accel_bias_mps2=C @ np.array([0.0, 0.0, 80e-6 * 9.80665]),
    )
    sol = run("differential", {}, pose, errors, duration_s=60.0)
    eps, nab = effective_errors_ned(pose, errors)
    assert sol.gyro_bias_ned_dph[1] is None and sol.accel_bias_ned_ug[:2] == [None, None]
    # to second order in the heading error the stage-1 frame inherits from eps_E (~1e-5 deg/h here)
    assert sol.gyro_bias_ned_dph[0] == pytest.approx(eps[0] / DPH, abs=1e-5)
    assert sol.gyro_bias_ned_dph[2] == pytest.approx(eps[2] / DPH, abs=1e-5)
    assert sol.accel_bias_ned_ug[2] == pytest.approx(nab[2] / 9.80665e-6, abs=1e-3)


@pytest.mark.parametrize("number", [1, 12, 36, 50])
def test_differential_biases_with_full_paper_errors_differ_only_by_tilt_leakage(number):
    """With horizontal accelerometer errors the stage-1 frame is tilted by the
    (unobservable) error/g; the gyro estimates then carry the Earth rate leaking through
    that tilt, phi x w_ie, and nothing else."""
    sc = paper_scenario(number)
    sol = run("differential", {}, sc.pose, sc.errors, duration_s=60.0)
    eps, nab = effective_errors_ned(sc.pose, sc.errors)
    w_b, f_b = sc.pose.truth_body()
    w_meas = measure(w_b[None], f_b[None], sc.errors)[0][0]
    w_ie = sc.pose.site.earth_rate_ned_rad_s
    in_stage1_frame = sol.C_bn.T @ w_meas - w_ie  # what the stage-1 frame sees: eps + leakage
    leak = np.cross(sol.error_ned_rad(sc.pose.C_bn), w_ie)
    assert sol.gyro_bias_ned_dph[0] == pytest.approx(in_stage1_frame[0] / DPH, abs=1e-7)
    assert sol.gyro_bias_ned_dph[2] == pytest.approx(in_stage1_frame[2] / DPH, abs=1e-7)
    # and the leakage is the first-order Earth rate through the tilt (plus ~1e-5 deg/h second order)
    assert in_stage1_frame[0] == pytest.approx(eps[0] + leak[0], abs=2e-5 * DPH)
    assert in_stage1_frame[2] == pytest.approx(eps[2] + leak[2], abs=2e-5 * DPH)
    g = sc.pose.site.gravity_mps2
    second_order_ug = (nab[0] ** 2 + nab[1] ** 2) / (2 * g) / 9.80665e-6
    assert sol.accel_bias_ned_ug[2] == pytest.approx(nab[2] / 9.80665e-6 - second_order_ug, abs=0.01)


def test_heading_error_scales_as_inverse_sqrt_time():
    pose = Pose(Site.from_deg(45.0), 0.01, 0.02, 1.0)
    arw = np.radians(0.002) / 60
    errors = ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=1e-4)
    times = (10.0, 40.0, 160.0)
    err = {t: [] for t in times}
    for seed in range(40):
        a = make_aligner("coarse", pose.site)
        done = 0.0
        for b in simulate_static(pose, errors, 50.0, max(times), seed=seed, block_s=10.0):
            a.update(b)
            done += 10.0
            if done in err:
                err[done].append(a.solution().error_ned_rad(pose.C_bn)[2])
    rms = [np.sqrt(np.mean(np.square(err[t]))) for t in times]
    slope = np.polyfit(np.log(times), np.log(rms), 1)[0]
    assert -0.65 < slope < -0.35
    theory = arw / (OMEGA_IE_RAD_S * np.cos(pose.site.latitude_rad) * np.sqrt(160.0))
    assert rms[-1] == pytest.approx(theory, rel=0.35)


def test_reported_sigma_is_the_measured_noise_bound():
    pose = Pose(Site.from_deg(45.0), 0.0, 0.0, 0.5)
    arw = np.radians(0.001) / 60
    sol = run(
        "coarse", {}, pose, ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=1e-4), duration_s=100.0
    )
    theory = np.degrees(arw / (OMEGA_IE_RAD_S * np.cos(np.radians(45.0)) * 10.0))
    assert sol.heading_sigma_deg == pytest.approx(theory, rel=0.1)
    assert "no sensor profile" in sol.sigma_basis


@pytest.mark.parametrize("method,opts", ALL)
def test_pitch_85_deg_noisy(method, opts):
    pose = Pose(Site.from_deg(30.0, 0.0, 100.0), np.radians(20.0), np.radians(85.0), np.radians(200.0))
    errors = ImuErrors(gyro_arw_rad_sqrt_s=np.radians(0.001) / 60, accel_vrw_mps_sqrt_s=1e-4)
    sol = run(method, opts, pose, errors, duration_s=120.0, seed=3)
    e = sol.error_ned_rad(pose.C_bn)
    assert abs(e[2]) < 4 * np.radians(sol.heading_sigma_deg)
    assert abs(sol.pitch_deg - 85.0) < 0.01


def test_streaming_block_size_does_not_change_the_answer():
    sc = paper_scenario(5)
    errors = sc.with_noise(np.radians(0.001) / 60, 1e-4)
    blocks = list(simulate_static(sc.pose, errors, 100.0, 60.0, seed=1, block_s=60.0))
    whole = blocks[0]
    for method, opts in ALL:
        a1 = make_aligner(method, sc.pose.site, None, **opts)
        a1.update(whole)
        a2 = make_aligner(method, sc.pose.site, None, **opts)
        for k in range(0, len(whole), 997):
            a2.update(whole.select(slice(k, k + 997)))
        d = attitude_error_ned(a1.solution().C_bn, a2.solution().C_bn)
        assert np.abs(d).max() < 1e-9, method


def test_invalid_samples_are_not_used():
    sc = paper_scenario(2)
    b = next(simulate_static(sc.pose, sc.errors, 100.0, 30.0, block_s=30.0))
    bad = b.gyro_rad_s.copy()
    bad[::10] = 1.0  # garbage on the samples flagged invalid
    valid = np.ones(len(b), dtype=bool)
    valid[::10] = False
    a = make_aligner("coarse", sc.pose.site)
    a.update(ImuBlock(b.t_s, bad, b.accel_mps2, valid))
    ref = make_aligner("coarse", sc.pose.site)
    ref.update(b)
    assert np.abs(attitude_error_ned(a.solution().C_bn, ref.solution().C_bn)).max() < 1e-9


def test_simulator_noise_has_the_profile_density():
    pose = Pose(Site.from_deg(45.0), 0, 0, 0)
    arw, vrw = 2e-6, 3e-4
    b = next(
        simulate_static(
            pose, ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=vrw), 200.0, 100.0, block_s=100.0
        )
    )
    assert b.gyro_rad_s.std(axis=0) == pytest.approx(np.full(3, arw * np.sqrt(200.0)), rel=0.03)
    assert b.accel_mps2.std(axis=0) == pytest.approx(np.full(3, vrw * np.sqrt(200.0)), rel=0.03)


def test_exp_log_match_scipy():
    rng = np.random.default_rng(7)
    from gyroservice.quat import exp_so3, log_so3

    for drawn in list(rng.normal(size=(50, 3))) + [
        np.array([1e-9, -2e-9, 3e-9]),
        np.array([0.0, 0.0, 3.1415]),
        np.zeros(3),
    ]:
        v = drawn if np.linalg.norm(drawn) < np.pi else drawn / np.linalg.norm(drawn) * 3.0
        assert np.allclose(exp_so3(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-13)
        C = Rotation.from_rotvec(v).as_matrix()
        assert np.allclose(log_so3(C), Rotation.from_matrix(C).as_rotvec(), atol=1e-10)


@pytest.mark.parametrize("method", ["coarse", "differential"])
def test_refined_solutions_reuse_the_jacobian_only_while_the_means_stay_put(method):
    """The daemon re-solves every 10 s of data. The sigma's Jacobian is reused while the
    means stay within JACOBIAN_REUSE_REL; the attitude is always fresh and the sigma
    stays what a fresh Jacobian gives."""
    from gyroservice.aligners.coarse import JACOBIAN_REUSE_REL

    pose = Pose(Site.from_deg(45.0), 0.01, -0.02, 0.5)
    errors = ImuErrors(gyro_arw_rad_sqrt_s=np.radians(0.002) / 60, accel_vrw_mps_sqrt_s=1e-4)
    a = make_aligner(method, pose.site)
    solves, seen = 0, []
    for b in simulate_static(pose, errors, 100.0, 300.0, seed=2, block_s=10.0):
        a.update(b)
        seen.append(b)
        if a.samples < 6000:
            continue
        sol = a.solution()
        solves += 1
        fresh = make_aligner(method, pose.site)
        fresh.update(ImuBlock.concat(seen))
        ref = fresh.solution()
        assert fresh.jacobian_evaluations == 1
        assert (
            np.array_equal(sol.C_bn, ref.C_bn) or np.abs(attitude_error_ned(sol.C_bn, ref.C_bn)).max() < 1e-12
        )
        assert sol.heading_sigma_deg == pytest.approx(ref.heading_sigma_deg, rel=2 * JACOBIAN_REUSE_REL)
        assert sol.tilt_sigma_deg == pytest.approx(ref.tilt_sigma_deg, rel=2 * JACOBIAN_REUSE_REL)
    assert solves == 25 and 1 <= a.jacobian_evaluations < solves

    # means that moved by more than the tolerance get a new Jacobian
    n_before = a.jacobian_evaluations
    w_tol = JACOBIAN_REUSE_REL * OMEGA_IE_RAD_S * np.cos(np.radians(45.0))
    moved = Pose(pose.site, 0.01, -0.02, 0.5 + 50 * w_tol / OMEGA_IE_RAD_S)
    for b in simulate_static(moved, errors, 100.0, 300.0, seed=3, block_s=300.0):
        a.update(b)
    a.solution()
    assert a.jacobian_evaluations == n_before + 1


def test_fine_filter_apparent_state_maps_are_inverse():
    """The apparent-basis measurement matrix must equal the true-error Jacobian of the
    residuals composed with Britting's map, and the map back to the true attitude must undo
    it (a sign slip would bias the heading or mis-shape its sigma)."""
    from gyroservice.aligners.fine import OBSERVABLE, FineAligner

    for lat in (-60.0, 10.0, 45.0, 70.0):
        f = FineAligner(Site.from_deg(lat))
        (wn, _, wd), g = f.w_ie, f.g_mps2
        # true errors [phi (3), eps (3), nab (3)] -> residuals, from phi x w_ie + eps, phi x f_n + nab
        H_true = np.zeros((6, 9))
        H_true[0:3, 0:3] = -np.array([[0, -wd, 0], [wd, 0, -wn], [0, wn, 0]])  # phi x w = -[w x] phi
        H_true[3:6, 0:3] = -np.array([[0, g, 0], [-g, 0, 0], [0, 0, 0]])  # f_n = [0, 0, -g]
        H_true[0:3, 3:6] = np.eye(3)
        H_true[3:6, 6:9] = np.eye(3)
        M = np.eye(9)  # true -> apparent
        M[0, 7], M[1, 6], M[2, 4], M[2, 7] = 1 / g, -1 / g, 1 / wn, wd / (wn * g)
        M[3, 6], M[5, 6] = wd / g, -wn / g
        assert np.allclose(f.H @ M[OBSERVABLE], H_true, atol=1e-15)
        assert np.allclose(f.T_true @ M, np.eye(9)[0:3], atol=1e-12)
