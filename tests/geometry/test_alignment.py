import numpy as np
import pytest
import torch

from semmap.geometry.alignment import DegenerateAlignment, apply_similarity, umeyama
from semmap.geometry.se3 import is_rigid, make_transform, quat_to_matrix


def rotation(seed: int) -> torch.Tensor:
    q = torch.randn(4, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return quat_to_matrix(q / q.norm())


@pytest.mark.parametrize("with_scale", [False, True])
def test_recovers_a_known_similarity_exactly(with_scale):
    points = torch.randn(50, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    R, t, s = rotation(3), torch.tensor([0.4, -1.2, 2.5], dtype=torch.float64), 2.7 if with_scale else 1.0
    target = s * points @ R.T + t
    R_hat, t_hat, s_hat = umeyama(points, target, with_scale)
    assert torch.allclose(R_hat, R, atol=1e-12)
    assert torch.allclose(t_hat, t, atol=1e-12)
    assert s_hat == pytest.approx(s, abs=1e-12)


def test_agrees_with_evo_on_noisy_points():
    from evo.core.geometry import umeyama_alignment

    g = torch.Generator().manual_seed(5)
    x = torch.randn(100, 3, generator=g, dtype=torch.float64)
    y = 0.6 * x @ rotation(7).T + 1.0 + 0.05 * torch.randn(100, 3, generator=g, dtype=torch.float64)
    for with_scale in (False, True):
        R, t, s = umeyama(x, y, with_scale)
        r_e, t_e, s_e = umeyama_alignment(x.numpy().T, y.numpy().T, with_scale)
        assert np.allclose(R.numpy(), r_e, atol=1e-12) and np.allclose(t.numpy(), t_e, atol=1e-12)
        assert s == pytest.approx(s_e, abs=1e-12)


def test_reflection_is_never_returned():
    x = torch.randn(30, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    y = x * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)  # a mirror image: best proper rotation only
    R, _, _ = umeyama(x, y)
    assert torch.linalg.det(R).item() == pytest.approx(1.0)


def test_degenerate_inputs_are_refused():
    line = torch.linspace(0, 1, 10, dtype=torch.float64)[:, None] * torch.tensor([[1.0, 2.0, 3.0]],
                                                                                   dtype=torch.float64)
    with pytest.raises(DegenerateAlignment, match="collinear"):
        umeyama(line, line + 1)
    with pytest.raises(DegenerateAlignment, match="at least 3"):
        umeyama(line[:2], line[:2])


def test_apply_similarity_moves_poses_rigidly():
    T = make_transform(torch.stack([rotation(i) for i in range(4)]), torch.randn(4, 3, dtype=torch.float64))
    R, t, s = rotation(9), torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64), 0.5
    out = apply_similarity(T, R, t, s)
    assert is_rigid(out)
    assert torch.allclose(out[:, :3, 3], s * T[:, :3, 3] @ R.T + t)
    assert torch.allclose(out[:, :3, :3], R @ T[:, :3, :3], atol=1e-12)
