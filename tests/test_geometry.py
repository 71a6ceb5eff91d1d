import math

import pytest
import torch

from semmap.geometry.projection import project_points, transform_points, unproject_depth
from semmap.geometry.se3 import invert, is_rigid, look_at, make_transform, matrix_to_quat, quat_to_matrix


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
