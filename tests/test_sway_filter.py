"""The sway filter's closed-form discretisation and its numpy stand-ins for scipy.linalg,
against scipy (an independent implementation of the same matrices)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm
from scipy.linalg import solve_continuous_lyapunov

from gyroservice.aligners import sway_filter as sf
from gyroservice.aligners.sway_filter import DP, DV, EPS, NAB, PSI, InsDiscretisation
from gyroservice.earth import Site
from gyroservice.quat import exp_so3, skew


def _van_loan_reference(dt, w_ie, q, f, C):
    """Van Loan's exponential of the full 15-state INS error model (scipy's expm)."""
    F = np.zeros((15, 15))
    F[PSI, EPS] = -C
    F[DV, PSI] = skew(f)
    F[DV, NAB] = C
    F[DV, DV] = -skew(w_ie)
    F[DP, DV] = np.eye(3)
    qc = np.zeros(15)
    qc[PSI], qc[DV], qc[EPS], qc[NAB] = q
    M = np.zeros((30, 30))
    M[:15, :15], M[:15, 15:], M[15:, 15:] = -F, np.diag(qc), F.T
    E = scipy_expm(M * dt)
    Phi = E[15:, 15:].T
    return Phi, Phi @ E[:15, 15:]


@pytest.mark.parametrize("dt", [0.01, 1.0, 0.37, 60.0])
def test_closed_form_equals_van_loan(dt):
    rng = np.random.default_rng(7)
    w_ie = Site.from_deg(55.0).earth_rate_ned_rad_s
    q = (4e-14, 1e-9, 2e-19, 3e-15)  # ARW^2, VRW^2, bias drift densities^2 (FOG class)
    f = np.array([0.3, -0.2, -9.81]) + rng.normal(0, 0.5, 3)
    # the epoch's mean attitude: not exactly a rotation
    C = 0.5 * (exp_so3(rng.normal(0, 1, 3)) + exp_so3(rng.normal(0, 1, 3)))
    Phi_ref, Q_ref = _van_loan_reference(dt, w_ie, q, f, C)
    Phi, Q = InsDiscretisation(dt, w_ie, *q)(f, C)
    assert np.abs(Phi - Phi_ref).max() < 1e-14 * np.abs(Phi_ref).max()
    scale = np.sqrt(np.outer(np.diag(Q_ref), np.diag(Q_ref)))
    assert np.abs(Q - Q_ref).max() < 1e-12 * scale.max()
    assert (np.abs(Q - Q_ref) <= 1e-12 * scale + 1e-300).all()  # every entry, relative to its own scale
    assert np.array_equal(Q, Q.T)


def test_numpy_stand_ins_equal_scipy():
    F, b, _ = sf.displacement_model(2 * np.pi / 25.0, 0.15)
    Q = np.outer(b, b)
    X = sf.lyapunov(F, Q)
    assert np.allclose(X, solve_continuous_lyapunov(F, -Q), rtol=0, atol=1e-13 * np.abs(X).max())
    M = np.vstack([np.hstack([-F, Q]), np.hstack([np.zeros_like(F), F.T])]) * 1.7
    assert np.allclose(sf.expm(M), scipy_expm(M), rtol=1e-13, atol=1e-15)
    S = np.array([[2.0, 0.3, -0.1], [0.3, 1.0, 0.2], [-0.1, 0.2, 0.5]]) * 1e-6
    assert np.allclose(sf._inv_spd3(S) @ S, np.eye(3), rtol=0, atol=1e-13)
