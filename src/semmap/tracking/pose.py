"""Camera pose from 2D-3D matches: PnP with RANSAC (OpenCV), then a robust Gauss-Newton refinement that also
uses the measured depth of each keypoint (motion-only bundle adjustment, as ORB-SLAM2's RGB-D tracking does).

Poses here are T_cw (world to camera) 4x4 float64; points are world (M,3); pixels (M,2) as (u, v).
"""

from __future__ import annotations

import cv2
import numpy as np

CHI2_2DOF = 5.991  # 95% of chi-square with 2 degrees of freedom (pixel residual)
CHI2_3DOF = 7.815  # 3 degrees of freedom (pixel + depth residual)


def to_rvec_tvec(T_cw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rvec, _ = cv2.Rodrigues(T_cw[:3, :3])
    return rvec.reshape(3, 1).astype(np.float64), T_cw[:3, 3].reshape(3, 1).astype(np.float64).copy()


def from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return T


def hat(w: np.ndarray) -> np.ndarray:
    """Vector (3,) -> skew-symmetric matrix (3,3) with hat(w) @ x = w x x."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


SMALL_ANGLE = 1e-4  # below this rotation angle (rad) the coefficients use their Taylor series


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exact SE(3) exponential: twist (6,) = (rotation vector w, translation rho) -> (4,4) [[R, V rho], [0, 1]].

    R = I + A W + B W^2 (Rodrigues), V = I + B W + C W^2 (the left Jacobian of SO(3)), W = hat(w), theta = |w|,
    A = sin(theta)/theta, B = (1 - cos(theta))/theta^2, C = (theta - sin(theta))/theta^3; below SMALL_ANGLE
    their series to theta^2 (error < theta^4 / 120).
    """
    xi = np.asarray(xi, np.float64).reshape(6)
    w, rho = xi[:3], xi[3:]
    theta2 = float(w @ w)
    theta = np.sqrt(theta2)
    if theta < SMALL_ANGLE:
        A, B, C = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0
    else:
        A = np.sin(theta) / theta
        B = 2.0 * np.sin(theta / 2) ** 2 / theta2  # (1 - cos) / theta^2 without the cancellation
        C = (theta - np.sin(theta)) / (theta2 * theta)
    W = hat(w)
    W2 = W @ W
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + A * W + B * W2
    T[:3, 3] = (np.eye(3) + B * W + C * W2) @ rho
    return T


def pnp_ransac(points_w: np.ndarray, uv: np.ndarray, K: np.ndarray, T_cw_guess: np.ndarray | None = None,
               threshold: float = 4.0, iterations: int = 100, confidence: float = 0.99,
               min_inliers: int = 10) -> tuple[np.ndarray | None, np.ndarray]:
    """cv2.solvePnPRansac -> (T_cw or None, inlier mask (M,))."""
    mask = np.zeros(points_w.shape[0], bool)
    if points_w.shape[0] < 6:
        return None, mask
    use_guess = T_cw_guess is not None
    rvec, tvec = to_rvec_tvec(T_cw_guess) if use_guess else (np.zeros((3, 1)), np.zeros((3, 1)))
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        points_w.astype(np.float64), uv.astype(np.float64), K, None, rvec, tvec, useExtrinsicGuess=use_guess,
        iterationsCount=int(iterations), reprojectionError=float(threshold), confidence=float(confidence),
        flags=cv2.SOLVEPNP_EPNP)
    if not ok or inliers is None or len(inliers) < min_inliers:
        return None, mask
    mask[inliers.reshape(-1)] = True
    return from_rvec_tvec(rvec, tvec), mask


def _residuals(T_cw, points_w, uv, K, inv_sigma, depth, inv_sigma_depth, jacobian: bool = True):
    """Normalised residuals (M,3) (u, v, depth; depth 0 where not measured) and their Jacobians (M,3,6)
    with respect to a left twist (rotation, translation) of T_cw."""
    p = points_w @ T_cw[:3, :3].T + T_cw[:3, 3]
    x, y, z = p[:, 0], p[:, 1], np.maximum(p[:, 2], 1e-6)
    fx, fy = K[0, 0], K[1, 1]
    iz = 1.0 / z
    xz, yz = x * iz, y * iz
    has_depth = depth > 0
    sd = np.where(has_depth, inv_sigma_depth, 0.0)
    r = np.empty((p.shape[0], 3))
    r[:, 0] = (fx * xz + K[0, 2] - uv[:, 0]) * inv_sigma
    r[:, 1] = (fy * yz + K[1, 2] - uv[:, 1]) * inv_sigma
    r[:, 2] = (z - depth) * sd
    if not jacobian:
        return r, None
    J = np.empty((p.shape[0], 3, 6))
    su, sv = fx * inv_sigma, fy * inv_sigma
    J[:, 0, 0] = -su * xz * yz
    J[:, 0, 1] = su * (1 + xz * xz)
    J[:, 0, 2] = -su * yz
    J[:, 0, 3] = su * iz
    J[:, 0, 4] = 0.0
    J[:, 0, 5] = -su * xz * iz
    J[:, 1, 0] = -sv * (1 + yz * yz)
    J[:, 1, 1] = sv * xz * yz
    J[:, 1, 2] = sv * xz
    J[:, 1, 3] = 0.0
    J[:, 1, 4] = sv * iz
    J[:, 1, 5] = -sv * yz * iz
    J[:, 2, 0] = sd * y
    J[:, 2, 1] = -sd * x
    J[:, 2, 2] = 0.0
    J[:, 2, 3] = 0.0
    J[:, 2, 4] = 0.0
    J[:, 2, 5] = sd
    return r, J


def _robust_cost(chi2: np.ndarray, active: np.ndarray, threshold: np.ndarray, robust: bool) -> tuple[float, np.ndarray]:
    """Huber cost of the active residuals and their IRLS weights (M,)."""
    w = active.astype(np.float64)
    if not robust:
        return float((w * chi2).sum()), w
    norm = np.sqrt(chi2)
    delta = np.sqrt(threshold)
    huber = np.where(norm <= delta, chi2, 2 * delta * norm - delta ** 2)
    return float((w * huber).sum()), w * np.where(norm <= delta, 1.0, delta / np.maximum(norm, 1e-12))


def refine_pose(T_cw: np.ndarray, points_w: np.ndarray, uv: np.ndarray, K: np.ndarray, inv_sigma: np.ndarray,
                depth: np.ndarray | None = None, inv_sigma_depth: np.ndarray | None = None, rounds: int = 4,
                iterations: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust motion-only refinement -> (T_cw, inlier mask (M,), chi2 (M,)).

    Residuals: pixel error / sigma (the keypoint's octave scale), and where depth (M,) > 0 the depth error /
    its sigma. `rounds` rounds of Levenberg-Marquardt with a Huber kernel, re-classifying outliers by the
    chi-square test after each round (outliers are left out of the next round, and may come back), as in
    ORB-SLAM2's PoseOptimization.
    """
    m = points_w.shape[0]
    depth = np.zeros(m) if depth is None else np.asarray(depth, np.float64)
    inv_sigma_depth = np.zeros(m) if inv_sigma_depth is None else np.asarray(inv_sigma_depth, np.float64)
    threshold = np.where(depth > 0, CHI2_3DOF, CHI2_2DOF)
    inlier = np.ones(m, bool)
    T = T_cw.copy()
    chi2 = np.zeros(m)
    for round_ in range(rounds):
        robust = round_ < rounds - 1
        lam = 1e-4
        r, J = _residuals(T, points_w, uv, K, inv_sigma, depth, inv_sigma_depth)
        cost, w = _robust_cost((r ** 2).sum(1), inlier, threshold, robust)
        for _ in range(iterations):
            Jw = J.reshape(-1, 6) * np.repeat(w, 3)[:, None]
            H = Jw.T @ J.reshape(-1, 6)
            g = Jw.T @ r.reshape(-1)
            step = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), -g)
            T_new = se3_exp(step) @ T
            r_new, _ = _residuals(T_new, points_w, uv, K, inv_sigma, depth, inv_sigma_depth, jacobian=False)
            cost_new, _ = _robust_cost((r_new ** 2).sum(1), inlier, threshold, robust)
            if cost_new <= cost:
                T, lam = T_new, max(lam / 10, 1e-7)
                converged = cost - cost_new < 1e-6 * cost or np.abs(step).max() < 1e-8
                r, J = _residuals(T, points_w, uv, K, inv_sigma, depth, inv_sigma_depth)
                cost, w = _robust_cost((r ** 2).sum(1), inlier, threshold, robust)
                if converged:
                    break
            else:
                lam *= 10
                if lam > 1e6:
                    break
        chi2 = (r ** 2).sum(1)
        inlier = chi2 <= threshold
        if inlier.sum() < 6:
            break
    # keep R orthonormal after the updates
    U, _, Vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = U @ Vt
    return T, inlier, chi2
