import math

import pytest
import torch

from semmap.geometry.projection import (pixel_rays, project_points, project_world, ray_grid, transform_points,
                                       unproject_depth, unproject_pixels, world_to_camera)
from semmap.geometry.se3 import (invert, is_rigid, look_at, make_transform, matrix_to_quat, quat_to_matrix,
                                 rotation_angle)


def random_rotations(n: int, seed: int = 0) -> torch.Tensor:
    q = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return quat_to_matrix(q / q.norm(dim=-1, keepdim=True))


def test_quaternion_round_trip_recovers_rotation():
    R = random_rotations(200)
    R_back = quat_to_matrix(matrix_to_quat(R))
    assert torch.allclose(R, R_back, atol=1e-10)
    assert is_rigid(make_transform(R, torch.zeros(200, 3, dtype=torch.float64)))


def test_quaternion_of_known_rotation():
    # 90 degrees about z: x -> y
    R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    q = matrix_to_quat(R)
    assert torch.allclose(q, torch.tensor([0, 0, math.sqrt(0.5), math.sqrt(0.5)], dtype=torch.float64))


def test_invert_is_inverse():
    T = make_transform(random_rotations(5), torch.randn(5, 3, dtype=torch.float64))
    eye = torch.eye(4, dtype=torch.float64).expand(5, 4, 4)
    assert torch.allclose(T @ invert(T), eye, atol=1e-12)


def test_unproject_then_project_returns_pixels():
    K = torch.tensor([[500.0, 0, 320], [0, 510.0, 240], [0, 0, 1]])
    depth = torch.rand(48, 64) * 3 + 0.5
    points = unproject_depth(depth, K).reshape(-1, 3)
    uv, z = project_points(points, K)
    v, u = torch.meshgrid(torch.arange(48.0), torch.arange(64.0), indexing="ij")
    assert torch.allclose(uv, torch.stack([u.reshape(-1), v.reshape(-1)], -1), atol=1e-3)
    assert torch.allclose(z, depth.reshape(-1))


def test_look_at_points_the_optical_axis_at_the_target():
    eye, target = torch.tensor([1.0, 2.0, 1.5]), torch.tensor([3.0, 2.5, 0.5])
    T = look_at(eye, target, torch.tensor([0.0, 0.0, 1.0]))
    assert is_rigid(T)
    target_c = transform_points(invert(T), target[None].double())[0]
    assert target_c[0].abs() < 1e-9 and target_c[1].abs() < 1e-9 and target_c[2] > 0
    # image y points down: a point above the target has negative y in the camera
    above_c = transform_points(invert(T), (target + torch.tensor([0, 0, 0.5]))[None].double())[0]
    assert above_c[1] < 0


@pytest.mark.parametrize("bad", [torch.diag(torch.tensor([1.0, 1.0, -1.0, 1.0])), torch.eye(4) * 2])
def test_is_rigid_refuses_reflections_and_scales(bad):
    bad = bad.clone()
    bad[3, 3] = 1.0
    assert not is_rigid(bad)


# -- world <-> pixels ---------------------------------------------------------------------------------------------
K_ODD = torch.tensor([[525.3, 0.0, 311.7], [0.0, 518.9, 247.2], [0.0, 0.0, 1.0]], dtype=torch.float64)


def random_scene(seed: int = 3, H: int = 48, W: int = 64):
    """Random depth (H,W) with holes, its valid mask, and a camera pose that is neither axis-aligned nor at 0."""
    gen = torch.Generator().manual_seed(seed)
    depth = torch.rand(H, W, generator=gen) * 4 + 0.3
    valid = torch.rand(H, W, generator=gen) > 0.2
    depth[~valid] = 0.0
    T_wc = look_at(torch.tensor([1.3, -0.7, 1.6]), torch.tensor([2.5, 1.8, 0.4]), torch.tensor([0.0, 0.0, 1.0]))
    return depth, valid, T_wc


def test_project_world_undoes_unproject_pixels():
    depth, valid, T_wc = random_scene()
    H, W = depth.shape
    points_w, index = unproject_pixels(depth, K_ODD, T_wc, valid)
    assert points_w.dtype == torch.float32 and points_w.shape == (int(valid.sum()), 3)
    assert torch.equal(index, valid.reshape(-1).nonzero().squeeze(1))  # row-major order
    uv, z = project_world(points_w, K_ODD, T_wc)
    assert torch.allclose(uv[:, 0], (index % W).float(), atol=2e-3)
    assert torch.allclose(uv[:, 1], (index // W).float(), atol=2e-3)
    assert torch.allclose(z, depth.reshape(-1)[index], rtol=1e-5)


def test_unproject_pixels_is_unproject_depth_moved_to_the_world():
    depth, valid, T_wc = random_scene(seed=5)
    points_w, _ = unproject_pixels(depth, K_ODD, T_wc, valid)
    expected = transform_points(T_wc, unproject_depth(depth.double(), K_ODD)[valid])
    assert torch.allclose(points_w.double(), expected, atol=2e-5)
    # float32 depth: the same points, the same shape as the float64 path
    assert unproject_depth(depth, K_ODD).dtype == torch.float32
    assert torch.allclose(unproject_depth(depth, K_ODD)[valid].double(), unproject_depth(depth.double(), K_ODD)[valid],
                          atol=1e-5)


def test_world_to_camera_is_the_inverse_pose():
    _, _, T_wc = random_scene()
    points_w = torch.randn(100, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    assert torch.allclose(world_to_camera(points_w, T_wc).double(), transform_points(invert(T_wc), points_w),
                          atol=1e-5)


def test_ray_grid_is_the_cached_float32_pixel_rays():
    grid = ray_grid(K_ODD, 6, 8)
    assert grid is ray_grid(K_ODD.clone(), 6, 8)  # cached by the values of K, not the tensor
    assert grid.dtype == torch.float32 and grid.shape == (48, 2)
    assert torch.equal(grid, pixel_rays(K_ODD, 6, 8, dtype=torch.float64).reshape(-1, 2).float())
    # hand-computed: pixel (row 2, column 5)
    assert grid[2 * 8 + 5].tolist() == pytest.approx([(5 - 311.7) / 525.3, (2 - 247.2) / 518.9], rel=1e-6)


# -- rotation angle -----------------------------------------------------------------------------------------------
def axis_angle(axis, angle: float) -> torch.Tensor:
    """Rodrigues' formula, written out independently of se3."""
    k = torch.as_tensor(axis, dtype=torch.float64)
    k = k / k.norm()
    S = torch.tensor([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * S + (1 - math.cos(angle)) * S @ S


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-3, math.pi / 2, 2.0, math.pi - 1e-6, math.pi])
def test_rotation_angle_of_known_rotations(angle):
    got = float(rotation_angle(axis_angle([0.3, -1.2, 0.5], angle)))
    assert got == pytest.approx(angle, rel=1e-7, abs=1e-12)


def test_rotation_angle_is_batched():
    angles = torch.tensor([[0.0, 0.1, 0.5], [1.0, 2.5, 3.1]], dtype=torch.float64)
    R = torch.stack([axis_angle([1.0, 2.0, -0.5 + i], float(a)) for i, a in enumerate(angles.reshape(-1))])
    got = rotation_angle(R.reshape(2, 3, 3, 3))
    assert got.shape == (2, 3) and torch.allclose(got, angles, atol=1e-12)
    assert torch.allclose(rotation_angle(R.transpose(-1, -2)), angles.reshape(-1), atol=1e-12)  # R^-1: same angle
