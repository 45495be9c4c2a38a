"""The rotation kernels of gyroservice.quat against scipy.spatial.transform.Rotation (an
independent implementation), and the named variants against their plain form."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gyroservice import quat

RNG = np.random.default_rng(19)


def _rotvecs(n: int = 40) -> np.ndarray:
    """Rotation vectors of every size: large (< pi), small, tiny (the series), zero."""
    big = RNG.normal(size=(n, 3))
    big *= (RNG.uniform(0.0, 3.1, n) / np.linalg.norm(big, axis=1))[:, None]
    small = 1e-3 * RNG.normal(size=(5, 3))
    tiny = 1e-9 * RNG.normal(size=(5, 3))
    return np.vstack([big, small, tiny, np.zeros((1, 3)), [[0.0, 0.0, 3.14159]]])


def _scipy_quat(phi: np.ndarray) -> np.ndarray:
    """scipy's quaternion (scalar last) as scalar first."""
    x, y, z, w = Rotation.from_rotvec(phi).as_quat().T
    return np.column_stack([w, x, y, z])


def _same_rotation(q: np.ndarray, ref: np.ndarray, atol: float) -> None:
    """Rows of q equal ref up to the sign of the whole quaternion."""
    sign = np.where(np.einsum("ij,ij->i", q, ref) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q * sign, ref, atol=atol)


def test_cross_and_skew_match_numpy() -> None:
    a, b = RNG.normal(size=(30, 3)), RNG.normal(size=(30, 3))
    np.testing.assert_allclose(quat.cross(a, b), np.cross(a, b), rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat.cross(a[0], b), np.cross(a[0], b), rtol=0, atol=1e-15)  # broadcast
    for v, u in zip(a, b, strict=False):
        np.testing.assert_allclose(quat.skew(v) @ u, np.cross(v, u), atol=1e-15)
    np.testing.assert_array_equal(quat.skew_n(a), np.array([quat.skew(v) for v in a]))
    eps = quat.LEVI_CIVITA
    np.testing.assert_allclose(np.einsum("ijk,ni,nj->nk", eps, a, b), np.cross(a, b), atol=1e-15)
    outer = (a[:, :, None] * b[:, None, :]).reshape(-1, 9)
    np.testing.assert_allclose(outer @ eps.reshape(9, 3), np.cross(a, b), atol=1e-15)


def test_quaternion_product_is_the_composition_of_rotations() -> None:
    p, q = _rotvecs(), _rotvecs()[::-1]
    qp, qq = _scipy_quat(p), _scipy_quat(q)
    ref = _scipy_quat((Rotation.from_rotvec(p) * Rotation.from_rotvec(q)).as_rotvec())
    _same_rotation(quat.quat_mul(qp, qq), ref, 1e-12)
    _same_rotation(quat.quat_mul_rows(qp, qq), ref, 1e-12)
    np.testing.assert_allclose(quat.quat_mul_rows(qp, qq), quat.quat_mul(qp, qq), rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        quat.quat_left(qp) @ qq[:, :, None], quat.quat_mul(qp, qq)[:, :, None], atol=1e-15
    )
    for a, b, r in zip(qp.tolist(), qq.tolist(), quat.quat_mul(qp, qq), strict=False):
        np.testing.assert_allclose(quat.quat_mul_unit_scalar(a, b), r / np.linalg.norm(r), atol=1e-15)


@pytest.mark.parametrize("variant", ["mul", "rows", "matrices"])
def test_prefix_product_is_the_running_composition(variant: str) -> None:
    phi = 0.3 * RNG.normal(size=(37, 3))
    q = _scipy_quat(phi)
    if variant == "matrices":
        out = quat.quat_prefix_product(quat.quat_left(q), np.matmul)[:, :, 0]
    else:
        out = quat.quat_prefix_product(q, quat.quat_mul if variant == "mul" else quat.quat_mul_rows)
    R = Rotation.identity()
    for k in range(len(phi)):
        R = R * Rotation.from_rotvec(phi[k])
        _same_rotation(out[k : k + 1], _scipy_quat(R.as_rotvec()[None, :]), 1e-12)


def test_rotation_vector_to_quaternion() -> None:
    phi = _rotvecs()
    ref = _scipy_quat(phi)
    np.testing.assert_allclose(quat.quat_from_rotvec(phi), ref, atol=1e-15)
    np.testing.assert_allclose(
        np.array([quat.quat_from_rotvec_scalar(*v) for v in phi.tolist()]), ref, atol=1e-15
    )
    np.testing.assert_allclose(quat.quat_from_rotvec_poly(phi), ref, atol=1e-15)


def test_poly_rotation_vector_quaternion_is_split_exact() -> None:
    """A row's quaternion does not depend on the other rows (the follower's bit-for-bit
    reproducibility under any split of the samples)."""
    phi = np.vstack([0.04 * RNG.normal(size=(20, 3)), RNG.normal(size=(3, 3))])
    whole = quat.quat_from_rotvec_poly(phi)
    parts = np.vstack([quat.quat_from_rotvec_poly(phi[k : k + 1]) for k in range(len(phi))])
    np.testing.assert_array_equal(whole, parts)


def test_quaternion_to_matrix() -> None:
    phi = _rotvecs()
    q = _scipy_quat(phi)
    ref = Rotation.from_rotvec(phi).as_matrix()
    for f in (quat.quat_to_dcm, quat.quat_to_dcm_rows, quat.quat_to_dcm_outer):
        np.testing.assert_allclose(f(q), ref, atol=1e-14, err_msg=f.__name__)
    one = np.array([quat.quat_to_dcm_scalar(*map(float, row)) for row in q])
    np.testing.assert_allclose(one, ref, atol=1e-14)
    np.testing.assert_allclose(one, quat.quat_to_dcm(q), rtol=0, atol=4e-16)  # the same formulas


def test_matrix_to_quaternion_and_log() -> None:
    phi = _rotvecs()
    for v in phi:
        C = Rotation.from_rotvec(v).as_matrix()
        q = np.array(quat.quat_from_dcm(C))
        assert q[0] >= 0.0
        _same_rotation(q[None, :], _scipy_quat(v[None, :]), 1e-12)
        np.testing.assert_allclose(quat.log_so3(C), Rotation.from_matrix(C).as_rotvec(), atol=1e-10)
        np.testing.assert_allclose(
            quat.rotvec_from_quat(tuple(q)), Rotation.from_matrix(C).as_rotvec(), atol=1e-10
        )


def test_matrix_to_quaternion_every_shepperd_branch() -> None:
    """Each of the four branches (trace largest, or one of the diagonal elements) is taken
    and right: rotations by ~pi about x, y, z and a small one."""
    for v in ([3.0, 0.1, -0.1], [0.1, 3.0, 0.1], [-0.1, 0.1, 3.0], [0.01, 0.02, 0.03]):
        C = Rotation.from_rotvec(v).as_matrix()
        _same_rotation(np.array(quat.quat_from_dcm(C))[None, :], _scipy_quat(np.array([v])), 1e-12)


def test_exp_so3_single_and_batched() -> None:
    phi = _rotvecs()
    ref = Rotation.from_rotvec(phi).as_matrix()
    np.testing.assert_allclose(quat.exp_so3_n(phi), ref, atol=1e-14)
    for v, R in zip(phi, ref, strict=False):
        np.testing.assert_allclose(quat.exp_so3(v), R, atol=1e-14)


def test_rotate_both_forms() -> None:
    phi = _rotvecs()
    C = Rotation.from_rotvec(phi).as_matrix()
    v = RNG.normal(size=(len(phi), 3))
    ref = Rotation.from_rotvec(phi).apply(v)
    np.testing.assert_allclose(quat.rotate(C, v), ref, atol=1e-14)
    np.testing.assert_allclose(quat.rotate_matmul(C, v), ref, atol=1e-14)
