"""PnP-RANSAC and the robust pose refinement on correspondences with a known answer."""

import cv2
import numpy as np

from semmap.tracking.pose import from_rvec_tvec, pnp_ransac, project, refine_pose, to_rvec_tvec

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def scene(n=300, seed=0):
    rng = np.random.default_rng(seed)
    T_cw = from_rvec_tvec(np.array([0.1, -0.2, 0.05]), np.array([0.3, -0.1, 0.2]))
    p_c = np.stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(1.0, 4.0, n)], 1)
    T_wc = np.linalg.inv(T_cw)
    points_w = p_c @ T_wc[:3, :3].T + T_wc[:3, 3]
    uv, z = project(T_cw, points_w, K)
    return T_cw, points_w, uv, z, rng


def pose_error(A, B):
    dR = A[:3, :3] @ B[:3, :3].T
    angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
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
