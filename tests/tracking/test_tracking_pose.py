"""PnP-RANSAC, the exact SE(3) exponential and the robust pose refinement on cases with a known answer."""

import cv2
import numpy as np
import pytest
import scipy.linalg
import torch
from kornia.geometry.liegroup import Se3
from scipy.spatial.transform import Rotation

from semmap.geometry.projection import project_points, transform_points
from semmap.geometry.se3 import rotation_angle
from semmap.tracking.pose import SMALL_ANGLE, from_rvec_tvec, hat, pnp_ransac, refine_pose, se3_exp, to_rvec_tvec

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def project(T_cw, points_w, K):
    uv, z = project_points(transform_points(torch.from_numpy(T_cw), torch.from_numpy(points_w)), torch.from_numpy(K))
    return uv.numpy(), z.numpy()


def scene(n=300, seed=0):
    rng = np.random.default_rng(seed)
    T_cw = from_rvec_tvec(np.array([0.1, -0.2, 0.05]), np.array([0.3, -0.1, 0.2]))
    p_c = np.stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(1.0, 4.0, n)], 1)
    T_wc = np.linalg.inv(T_cw)
    points_w = p_c @ T_wc[:3, :3].T + T_wc[:3, 3]
    uv, z = project(T_cw, points_w, K)
    return T_cw, points_w, uv, z, rng


def pose_error(A, B):
    """(rotation angle in degrees, translation distance) between two poses (4,4)."""
    angle = np.degrees(float(rotation_angle(torch.from_numpy(A[:3, :3] @ B[:3, :3].T))))
    return angle, np.linalg.norm(A[:3, 3] - B[:3, 3])


def test_rvec_round_trip():
    T, *_ = scene()
    assert np.allclose(from_rvec_tvec(*to_rvec_tvec(T)), T)


def test_refinement_recovers_the_exact_pose_from_a_perturbed_start():
    T_cw, points_w, uv, z, _ = scene()
    start = from_rvec_tvec(np.array([0.12, -0.17, 0.07]), np.array([0.33, -0.12, 0.16]))
    T, inlier, chi2 = refine_pose(start, points_w, uv, K, np.ones(len(uv)), z, np.full(len(uv), 100.0))
    angle, dist = pose_error(T, T_cw)
    assert angle < 1e-6 and dist < 1e-8
    assert inlier.all() and chi2.max() < 1e-12


def test_ransac_and_refinement_reject_outliers():
    T_cw, points_w, uv, z, rng = scene()
    noisy = uv + rng.normal(0, 0.5, uv.shape)
    bad = rng.choice(len(uv), 90, replace=False)  # 30% gross outliers
    noisy[bad] += rng.uniform(30, 80, (90, 2)) * rng.choice([-1, 1], (90, 2))
    T0, mask = pnp_ransac(points_w, noisy, K, None, threshold=3.0, iterations=300)
    assert T0 is not None and not mask[bad].any() and mask.sum() > 180
    T, inlier, _ = refine_pose(T0, points_w, noisy, K, np.full(len(uv), 1 / 0.5), z, np.full(len(uv), 200.0))
    assert not inlier[bad].any() and inlier.sum() >= 190
    angle, dist = pose_error(T, T_cw)
    assert angle < 0.05 and dist < 0.003
    # agrees with OpenCV's own Levenberg-Marquardt refinement on the inliers (pixel residuals only)
    rvec, tvec = cv2.solvePnPRefineLM(points_w[inlier], noisy[inlier], K, None, *to_rvec_tvec(T0))
    T_pix, _, _ = refine_pose(T0, points_w[inlier], noisy[inlier], K, np.ones(int(inlier.sum())), rounds=1,
                              iterations=30)
    angle, dist = pose_error(T_pix, from_rvec_tvec(rvec, tvec))
    assert angle < 1e-4 and dist < 1e-5


def test_ransac_refuses_too_few_points():
    T_cw, points_w, uv, _, _ = scene(5)
    T, mask = pnp_ransac(points_w, uv, K)
    assert T is None and not mask.any()


def test_exact_depth_residuals_make_the_pose_more_accurate():
    T_cw, points_w, uv, z, rng = scene(200, seed=3)
    noisy = uv + rng.normal(0, 1.5, uv.shape)
    errors = []
    for depth_weight in (0.0, 1000.0):  # depth exact to 1 mm
        T, _, _ = refine_pose(T_cw, points_w, noisy, K, np.full(len(uv), 1 / 1.5), z, np.full(len(uv), depth_weight))
        errors.append(pose_error(T, T_cw)[1])
    assert errors[1] < 0.6 * errors[0] and errors[1] < 0.001


def twist_matrix(xi):
    """The se(3) matrix (4,4) of a twist (rotation vector, translation): scipy's expm of it is the reference."""
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = hat(xi[:3]), xi[3:]
    return M


def test_se3_exp_of_a_screw_about_z_is_the_hand_computed_matrix():
    # rotation phi about z with translation rho along x: the camera moves on a circle arc,
    # t = V rho = (rho / phi) (sin phi, 1 - cos phi, 0), not rho itself
    phi, rho = 0.7, 0.3
    T = se3_exp(np.array([0.0, 0.0, phi, rho, 0.0, 0.0]))
    c, s = np.cos(phi), np.sin(phi)
    expected = np.array([[c, -s, 0, rho * s / phi], [s, c, 0, rho * (1 - c) / phi], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert np.allclose(T, expected, atol=1e-15, rtol=0)
    assert not np.allclose(T[:3, 3], [rho, 0, 0], atol=1e-3)  # the old translation-as-is answer
    # a pure translation and a pure rotation
    assert np.array_equal(se3_exp(np.array([0, 0, 0, 1.0, -2.0, 3.0]))[:3, 3], [1.0, -2.0, 3.0])
    assert np.allclose(se3_exp(np.array([0.1, -0.2, 0.3, 0, 0, 0]))[:3, :3],
                       Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix(), atol=1e-15)


def test_se3_exp_agrees_with_the_matrix_exponential_and_kornia():
    rng = np.random.default_rng(7)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0, 3.1) / np.linalg.norm(w)
        xi = np.concatenate([w, rng.normal(size=3)])
        T = se3_exp(xi)
        assert np.allclose(T, scipy.linalg.expm(twist_matrix(xi)), atol=1e-13, rtol=0)
        # kornia orders the twist (translation, rotation)
        ref = Se3.exp(torch.from_numpy(np.concatenate([xi[3:], xi[:3]]))[None]).matrix()[0].detach().numpy()
        assert np.allclose(T, ref, atol=1e-12, rtol=0)


def test_se3_exp_of_log_is_the_identity_map():
    rng = np.random.default_rng(3)
    for _ in range(30):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = rng.normal(size=3)
        if np.linalg.norm(Rotation.from_matrix(T[:3, :3]).as_rotvec()) > 3.0:
            continue  # logm's branch near pi
        M = np.real(scipy.linalg.logm(T))
        xi = np.array([M[2, 1], M[0, 2], M[1, 0], *M[:3, 3]])
        assert np.allclose(se3_exp(xi), T, atol=1e-12, rtol=0)
        xi_k = Se3.from_matrix(torch.from_numpy(T)[None]).log()[0].detach().numpy()
        assert np.allclose(xi, np.concatenate([xi_k[3:], xi_k[:3]]), atol=1e-10)


@pytest.mark.parametrize("theta", [0.0, 1e-12, 1e-8, 1e-6, 0.5 * SMALL_ANGLE, 0.999 * SMALL_ANGLE, SMALL_ANGLE,
                                   1.001 * SMALL_ANGLE, 1e-3])
def test_se3_exp_small_angles_are_accurate_and_continuous(theta):
    axis = np.array([0.48, -0.6, 0.64])
    xi = np.concatenate([theta * axis, [0.2, -0.1, 0.4]])
    T = se3_exp(xi)
    assert np.allclose(T, scipy.linalg.expm(twist_matrix(xi)), atol=1e-16, rtol=0)
    # to first order: R = I + W, t = rho + w x rho / 2
    first = np.eye(4)
    first[:3, :3] += hat(xi[:3])
    first[:3, 3] = xi[3:] + np.cross(xi[:3], xi[3:]) / 2
    assert np.abs(T - first).max() <= theta ** 2 + 1e-16
    U, _, Vt = np.linalg.svd(T[:3, :3])
    assert np.abs(T[:3, :3] - U @ Vt).max() < 1e-15


def test_refinement_converges_from_a_far_start():
    # 15 degrees and 25 cm off: Levenberg-Marquardt steps on the exact exponential reach the exact pose
    T_cw, points_w, uv, z, _ = scene(seed=5)
    start = se3_exp(np.array([0.15, -0.17, 0.1, 0.1, 0.2, -0.1])) @ T_cw
    T, inlier, chi2 = refine_pose(start, points_w, uv, K, np.ones(len(uv)), rounds=1, iterations=30)
    angle, dist = pose_error(T, T_cw)
    assert angle < 1e-9 and dist < 1e-12 and inlier.all()
