"""Value tests of the Sem-SLAM field's parts: grids, fusion, density, rendering, rays, patches, losses, bounds."""

from __future__ import annotations

import math

import pytest
import torch

from semmap.errors import ConfigError
from semmap.neural.batch import FieldView, RayBatch, sample_patches
from semmap.neural.bounds import bounds_from_views, check_bounds
from semmap.neural.decoders import Decoders, sdf_density
from semmap.neural.field import SemanticField, render_rays
from semmap.neural.fusion import Fusion, SelfAttention, ShapeFeatures, cross_attention, token_scores, weighted_tokens
from semmap.neural.grids import FeatureGrid, normalise, sample_plane_sets, sample_volume
from semmap.neural.losses import LossWeights, as_patches, l1_ssim, sdf_terms
from semmap.neural.optimise import Sampling, step_losses
from semmap.neural.rays import box_range, ray_samples
from semmap.neural.render import composite, first_crossing, render_weights

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# two channels of f(x,y,z) = a x + b y + c z + d
COEFFS = torch.tensor([[0.7, -1.3, 2.1, 0.4], [-0.5, 0.9, 0.3, -1.2]])


def linear_field(points: torch.Tensor) -> torch.Tensor:
    """(N,3) -> (N,2): the two linear channels of COEFFS."""
    return points @ COEFFS[:, :3].T + COEFFS[:, 3]


def points_in(lo, hi, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(lo), torch.tensor(hi)
    return lo + torch.rand(n, 3, generator=g) * (hi - lo)


# ---------------------------------------------------------------- grids


def dense_linear_grid():
    lo, hi = (-1.0, 0.0, 0.5), (1.0, 1.5, 1.5)
    grid = FeatureGrid(torch.tensor(lo), torch.tensor(hi), 0.5, 2, kind="dense")
    assert tuple(grid.data.shape) == (2, 3, 4, 5)  # (C, Z, Y, X): 1 m / 0.5 + 1, 1.5 m / 0.5 + 1, 2 m / 0.5 + 1
    zs, ys, xs = (torch.linspace(lo[a], hi[a], n) for a, n in ((2, 3), (1, 4), (0, 5)))
    Z, Y, X = torch.meshgrid(zs, ys, xs, indexing="ij")
    vertices = torch.stack([X, Y, Z], dim=-1).reshape(-1, 3)
    with torch.no_grad():
        grid.data.copy_(linear_field(vertices).T.reshape(2, 3, 4, 5))
    return grid, lo, hi, vertices


def test_dense_grid_reproduces_linear_field():
    grid, lo, hi, vertices = dense_linear_grid()
    with torch.no_grad():
        p = points_in(lo, hi, 200)
        assert torch.allclose(grid(p), linear_field(p), atol=1e-5)
        assert torch.allclose(grid(vertices), linear_field(vertices), atol=1e-5)
        # sample_volume directly on normalised coordinates: the box corner (1,1,1) is the last vertex
        corner = sample_volume(grid.data, torch.ones(1, 3))
        assert torch.allclose(corner, linear_field(torch.tensor([hi])), atol=1e-5)


def test_dense_grid_holds_border_outside():
    grid, lo, hi, _ = dense_linear_grid()
    with torch.no_grad():
        outside = torch.tensor([[5.0, 0.7, 1.0]])  # x beyond hi: the value at x = hi
        assert torch.allclose(grid(outside), linear_field(torch.tensor([[1.0, 0.7, 1.0]])), atol=1e-5)


def test_planes_grid_reproduces_linear_field():
    lo, hi = (0.0, 0.0, 0.0), (2.0, 1.0, 0.5)
    grid = FeatureGrid(torch.tensor(lo), torch.tensor(hi), 0.25, 2, kind="planes")
    R = 9  # the largest side: 2 m / 0.25 + 1
    assert tuple(grid.data.shape) == (3, 2, R, R)
    # each plane axis covers [-1,1] over its own extent: vertex k of axis a sits at lo_a + k/(R-1) * extent_a
    x, y, z = (torch.linspace(lo[a], hi[a], R) for a in range(3))
    a, b, c, d = (COEFFS[:, i] for i in range(4))  # (2,) each
    data = torch.zeros(3, 2, R, R)
    data[0] = a[:, None, None] * x[None, None, :] + b[:, None, None] * y[None, :, None]  # xy: rows y, columns x
    data[1] = c[:, None, None] * z[None, :, None] + d[:, None, None]  # xz: rows z, columns x
    with torch.no_grad():
        grid.data.copy_(data)
        p = points_in(lo, hi, 200, seed=1)
        assert torch.allclose(grid(p), linear_field(p), atol=1e-5)
        corners = torch.tensor([lo, hi, [2.0, 0.0, 0.5]])
        assert torch.allclose(grid(corners), linear_field(corners), atol=1e-5)


def test_product_planes_multiply_the_three_lookups():
    """kind planes_product: a field a(x) b(y) c(z) of one linear factor per axis, stored on the planes (xy holds a(x),
    xz holds c(z), yz holds b(y)), is reproduced exactly; it starts near one."""
    lo, hi = (0.0, 0.0, 0.0), (2.0, 1.0, 0.5)
    grid = FeatureGrid(torch.tensor(lo), torch.tensor(hi), 0.25, 1, kind="planes_product")
    assert abs(float(grid.data.mean()) - 1.0) < 0.01
    R = grid.data.shape[-1]
    x, y, z = (torch.linspace(lo[a], hi[a], R) for a in range(3))
    data = torch.ones(3, 1, R, R)
    data[0, 0] = (1.0 + 0.5 * x)[None, :].expand(R, R)   # xy plane: rows y, columns x -> a(x)
    data[1, 0] = (2.0 - z)[:, None].expand(R, R)         # xz plane: rows z, columns x -> c(z)
    data[2, 0] = (0.5 + 3.0 * y)[:, None].expand(R, R).T  # yz plane: rows z, columns y -> b(y)
    with torch.no_grad():
        grid.data.copy_(data)
        p = points_in(lo, hi, 200, seed=2)
        expected = (1.0 + 0.5 * p[:, 0]) * (0.5 + 3.0 * p[:, 1]) * (2.0 - p[:, 2])
        assert torch.allclose(grid(p)[:, 0], expected, atol=1e-5)
        sets = sample_plane_sets([grid.data, grid.data], normalise(p, grid.lo, grid.hi), "planes_product")
        assert all(torch.allclose(part[:, 0], expected, atol=1e-5) for part in sets)


def test_normalise_and_grid_kind():
    lo, hi = torch.tensor([0.0, -1.0, 2.0]), torch.tensor([2.0, 1.0, 3.0])
    x = normalise(torch.tensor([[0.0, -1.0, 2.0], [2.0, 1.0, 3.0], [1.0, 0.5, 2.25]]), lo, hi)
    assert torch.allclose(x, torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [0.0, 0.5, -0.5]]))
    with pytest.raises(ValueError, match="grid kind"):
        FeatureGrid(lo, hi, 0.5, 2, kind="octree")


# ---------------------------------------------------------------- rendering


def test_render_weights_bounds_and_total():
    torch.manual_seed(0)
    sigma = torch.rand(50, 40) * 0.3
    sigma[:5] *= 20.0  # some opaque rays
    w = render_weights(sigma)
    assert bool((w >= 0).all())
    assert bool((w.sum(1) <= 1 + 1e-6).all())
    assert torch.allclose(w.sum(1), 1 - torch.exp(-sigma.sum(1)), atol=1e-6)


def test_render_weights_by_hand():
    w = render_weights(torch.tensor([[0.5, 1.0, 2.0], [0.0, 0.0, 0.0]]))
    # w0 = 1 - e^-0.5; w1 = e^-0.5 (1 - e^-1); w2 = e^-1.5 (1 - e^-2)
    expected = torch.tensor([[0.3934693, 0.3834005, 0.1929328], [0.0, 0.0, 0.0]])
    assert torch.allclose(w, expected, atol=1e-6)
    assert torch.allclose(composite(w, torch.tensor([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0]])),
                          torch.tensor([0.3934693 + 2 * 0.3834005 + 3 * 0.1929328, 0.0]), atol=1e-6)
    values = torch.arange(6.0).reshape(1, 3, 2)  # (R,S,D)
    assert torch.allclose(composite(w[:1], values),
                          torch.tensor([[2 * 0.3834005 + 4 * 0.1929328, 0.3934693 + 3 * 0.3834005 + 5 * 0.1929328]]),
                          atol=1e-6)


def test_sdf_density_by_hand():
    sigma = sdf_density(torch.tensor([0.0, 1.0, -1.0]), torch.tensor(0.5))
    s = 1 / (1 + math.exp(2.0))  # sigmoid(-2)
    assert torch.allclose(sigma, torch.tensor([1.0, 2 * s, 2 * (1 - s)]), atol=1e-6)


def test_planted_plane_depth():
    z0, alpha = 2.0, torch.tensor(0.05)
    g = torch.Generator().manual_seed(3)
    R, S = 6, 700
    base = torch.linspace(0.5, 4.0, S)
    t = (base + torch.rand(R, S, generator=g) * (3.5 / S)).sort(dim=1).values  # jittered, ~5 mm apart
    d = (z0 - t) / 0.01  # signed distance in centimetres
    w = render_weights(sdf_density(d, alpha))
    total = w.sum(1)
    depth = composite(w, t) / total
    assert bool((total > 0.99).all())
    assert bool(((depth - z0).abs() < 0.01).all()), depth


def test_first_crossing():
    t = torch.linspace(0.5, 4.0, 15).expand(3, 15).clone()  # 0.25 apart
    crossings = torch.tensor([1.1, 2.3, 3.37])
    sdf = crossings[:, None] - t
    depth, found = first_crossing(t, sdf)
    assert bool(found.all())
    assert torch.allclose(depth, crossings, atol=1e-5)
    # always positive: none; positive then negative then positive: the first crossing
    sdf2 = torch.stack([torch.ones(15), torch.cat([1.0 - t[0, :8], t[0, 8:] - 3.0])])
    depth2, found2 = first_crossing(t[:2], sdf2)
    assert found2.tolist() == [False, True]
    assert depth2[0].item() == 0.0
    assert abs(depth2[1].item() - 1.0) < 1e-5


# ---------------------------------------------------------------- fusion


def explicit_cross(q, k, v):
    out = []
    for n in range(q.shape[0]):
        scores = q[n] @ k[n].T / (k[n] * k[n]).sum(1)[None, :]
        out.append(torch.softmax(scores, dim=-1) @ v[n])
    return torch.stack(out)


def test_cross_attention_matches_loop():
    torch.manual_seed(0)
    q, k, v = (torch.randn(5, 3, 4) for _ in range(3))
    out = cross_attention(q, k, v)
    assert out.shape == (5, 3, 4)
    assert torch.allclose(out, explicit_cross(q, k, v), atol=1e-6)
    # equal key tokens: uniform attention, each output token the mean of the values
    k_same = k[:, :1].expand(5, 3, 4)
    assert torch.allclose(cross_attention(q, k_same, v), v.mean(1, keepdim=True).expand(5, 3, 4), atol=1e-6)


def test_self_attention_by_hand():
    torch.manual_seed(0)
    sa = SelfAttention(4)
    x = torch.randn(6, 3, 4)
    with torch.no_grad():
        assert sa(x).shape == (6, 3, 4)
        sa.q.weight.zero_()  # all scores zero: uniform weights
        sa.v.weight.copy_(torch.eye(4))
        assert torch.allclose(sa(x), x.mean(1, keepdim=True).expand(6, 3, 4), atol=1e-6)
        sa.q.weight.copy_(torch.eye(4))
        sa.k.weight.copy_(torch.eye(4))
        expected = torch.stack([torch.softmax(x[n] @ x[n].T / 2.0, dim=-1) @ x[n] for n in range(6)])
        assert torch.allclose(sa(x), expected, atol=1e-6)


def test_attention_permutation_equivariant():
    torch.manual_seed(1)
    N, K, C = 7, 3, 4
    geo, rgb, sem, shape = (torch.randn(N, K, C) for _ in range(4))
    perm = torch.randperm(N)
    sa, sf = SelfAttention(C), ShapeFeatures(K, C)
    pos = torch.rand(N, 3) * 2 - 1
    with torch.no_grad():
        assert torch.allclose(cross_attention(geo, shape, sem)[perm], cross_attention(geo[perm], shape[perm], sem[perm]),
                              atol=1e-6)
        assert torch.allclose(sa(geo)[perm], sa(geo[perm]), atol=1e-6)
        assert sf(pos).shape == (N, K, C)
        assert torch.allclose(sf(pos)[perm], sf(pos[perm]), atol=1e-6)
        for mode in ("concat", "cross", "cross_self"):
            fusion = Fusion(K, C, mode)
            out = fusion(geo, rgb, sem, shape)
            assert fusion.width == 4 * K * C
            assert out.shape == (N, fusion.width)
            assert torch.allclose(out[perm], fusion(geo[perm], rgb[perm], sem[perm], shape[perm]), atol=1e-6)


def test_fusion_layouts():
    torch.manual_seed(2)
    N, K, C = 4, 3, 4
    geo, rgb, sem, shape = (torch.randn(N, K, C) for _ in range(4))
    with torch.no_grad():
        concat = Fusion(K, C, "concat")(geo, rgb, sem, shape)
        assert torch.equal(concat, torch.cat([sem.reshape(N, -1), rgb.reshape(N, -1), geo.reshape(N, -1),
                                              shape.reshape(N, -1)], dim=1))
        cross = Fusion(K, C, "cross")(geo, rgb, sem, shape)
        t_sem = explicit_cross(geo, shape, sem)  # the paper's T_sem = softmax(f_geo f_shape^T / ||f_shape||^2) f_sem
        assert torch.allclose(cross[:, :K * C], t_sem.reshape(N, -1), atol=1e-6)
        assert torch.equal(cross[:, K * C:2 * K * C], rgb.reshape(N, -1))  # appearance takes no part in attention
    with pytest.raises(ValueError, match="fusion must be one of"):
        Fusion(K, C, "sum")


# ---------------------------------------------------------------- rays


def test_box_range_inside_and_outside():
    lo, hi = torch.zeros(3), torch.ones(3)
    origins = torch.tensor([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.2, 0.7, 0.4], [0.2, 0.7, 0.4], [0.5, 0.5, 0.5]])
    dirs = torch.tensor([[1.0, 0, 0], [0, -2.0, 0], [-1.0, 0, 0], [0, 0, 0.5], [1.0, 1.0, 0]])
    near, far = box_range(origins, dirs, lo, hi, 0.05)
    assert torch.allclose(near, torch.full((5,), 0.05))
    assert torch.allclose(far, torch.tensor([0.5, 0.25, 0.2, 1.2, 0.5]), atol=1e-6)
    # outside: towards the box (enters at 1, leaves at 2), and away from it
    o2 = torch.tensor([[-1.0, 0.5, 0.5], [2.0, 0.5, 0.5], [0.5, 3.0, 0.5]])
    d2 = torch.tensor([[1.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    near2, far2 = box_range(o2, d2, lo, hi, 0.05)
    assert torch.allclose(near2[0], torch.tensor(1.0)) and torch.allclose(far2[0], torch.tensor(2.0))
    assert bool((far2[1:] <= near2[1:]).all())


def test_ray_samples_surface_band():
    g = torch.Generator().manual_seed(0)
    depth = torch.tensor([3.0, 3.5, 0.0, 2.8])
    strat, surface, band = 8, 6, 0.1
    near, far = 0.5, 2.0  # the stratified samples stay clear of every band
    t = ray_samples(near, far, depth, strat, surface, band, generator=g)
    assert t.shape == (4, strat + surface)
    assert bool((t[:, 1:] >= t[:, :-1]).all())
    for r in (0, 1, 3):
        assert int(((t[r] - depth[r]).abs() <= band).sum()) == surface
        assert int(((t[r] >= near) & (t[r] <= far)).sum()) == strat
    assert bool(((t[2] >= near) & (t[2] <= far)).all())  # no depth: no clustered samples
    # per-ray near/far, bin centres (no jitter): stratified centres 0.25 .. 3.75 (0.5 apart) avoid [1.9, 2.1]
    t2 = ray_samples(torch.zeros(2), torch.full((2,), 4.0), torch.tensor([2.0, 0.0]), 8, 4, 0.1, jitter=False)
    assert int(((t2[0] - 2.0).abs() <= 0.1).sum()) == 4
    assert torch.allclose(t2[0, :4], torch.tensor([0.25, 0.75, 1.25, 1.75]))
    assert torch.allclose(t2[0, 4:8], torch.tensor([1.925, 1.975, 2.025, 2.075]))
    assert bool(((t2[1] >= 0.0) & (t2[1] <= 4.0)).all())
    assert int(((t2[1] - 2.0).abs() <= 0.1).sum()) == 0  # no depth: no samples around a surface


# ---------------------------------------------------------------- patches


def make_view(index: int, H: int = 12, W: int = 16) -> FieldView:
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    rgb = torch.stack([u / W, v / H, torch.full_like(u, 0.5 * index)])
    depth = 1.0 + (u + v) / 10.0 + index
    probs = torch.full((4, H, W), 0.1)
    cls = 1 + (u.long() + index) % 3
    probs.scatter_(0, cls[None], 0.7)
    labelled = ((u + v).long() % 2 == 0) if index == 0 else torch.ones(H, W, dtype=torch.bool)
    K = torch.tensor([[20.0, 0.0, 7.5], [0.0, 25.0, 5.5], [0.0, 0.0, 1.0]])
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.0, 0.0, 0.0]) if index == 0 else torch.tensor([1.0, 2.0, 3.0])
    return FieldView(rgb, depth, probs, labelled, K, T, features=torch.stack([u, v]), name=f"v{index}")


def test_sample_patches_pixels():
    views = [make_view(0), make_view(1)]
    P, p = 6, 3
    g = torch.Generator().manual_seed(4)
    batch = sample_patches(views, P, p, generator=g)
    R = P * p * p
    assert batch.origins.shape == (R, 3) and batch.dirs.shape == (R, 3) and batch.rgb.shape == (R, 3)
    assert batch.depth.shape == (R,) and batch.probs.shape == (R, 4) and batch.labels.shape == (R,)
    assert batch.patch == p and batch.features.shape == (R, 2)
    assert torch.allclose(batch.dirs[:, 2], torch.ones(R))
    u = batch.dirs[:, 0] * 20.0 + 7.5
    v = batch.dirs[:, 1] * 25.0 + 5.5
    assert torch.allclose(u, u.round(), atol=1e-4) and torch.allclose(v, v.round(), atol=1e-4)
    u, v = u.round().long(), v.round().long()
    assert bool(((u >= 0) & (u < 16) & (v >= 0) & (v < 12)).all())
    which = batch.origins[:, 0].round().long()  # view 0 at the origin, view 1 at (1, 2, 3)
    assert bool(((batch.origins == 0).all(1) | (batch.origins == torch.tensor([1.0, 2.0, 3.0])).all(1)).all())
    for r in range(R):
        view = views[int(which[r])]
        assert torch.allclose(batch.rgb[r], view.rgb[:, v[r], u[r]])
        assert batch.depth[r] == view.depth[v[r], u[r]]
        assert torch.equal(batch.probs[r], view.probs[:, v[r], u[r]])
        assert torch.equal(batch.features[r], view.features[:, v[r], u[r]])
        assert bool(batch.labelled[r]) == bool(view.labelled[v[r], u[r]])
        expected = 1 + (int(u[r]) + int(which[r])) % 3 if bool(batch.labelled[r]) else 0
        assert int(batch.labels[r]) == expected
    assert bool((batch.labels[~batch.labelled] == 0).all()) and bool((~batch.labelled).any())
    # patches: contiguous p x p blocks, row-major, each from one view
    uv = as_patches(torch.stack([u, v], dim=1).float(), p)  # (P,2,p,p)
    steps = torch.arange(p, dtype=torch.float32)
    assert torch.equal(uv[:, 0] - uv[:, 0, :, :1], steps.expand(P, p, p))
    assert torch.equal(uv[:, 1] - uv[:, 1, :1, :], steps[:, None].expand(P, p, p))
    views_per_patch = which.reshape(P, p * p)
    assert bool((views_per_patch == views_per_patch[:, :1]).all())
    with pytest.raises(ValueError):
        sample_patches([], 1, p)


# ---------------------------------------------------------------- losses


def test_l1_ssim():
    torch.manual_seed(0)
    p = 4
    pred = torch.rand(3 * p * p, 3)
    assert abs(l1_ssim(pred, pred.clone(), p, 0.2).item()) < 1e-6
    assert abs(l1_ssim(pred, pred.clone(), p, 0.0).item()) < 1e-6
    other = torch.rand(3 * p * p, 3)
    assert l1_ssim(pred, other, p, 0.2).item() > 0.01
    # L1 alone, by hand: constants 0.2 against 0.5
    assert abs(l1_ssim(torch.full((p * p, 3), 0.2), torch.full((p * p, 3), 0.5), p, 0.0).item() - 0.3) < 1e-6
    # a mask keeps the L1 to its rays: errors only where masked off give 0
    mask = torch.ones(3 * p * p, dtype=torch.bool)
    mask[:p * p] = False
    shifted = pred.clone()
    shifted[:p * p] = 1 - shifted[:p * p]
    assert abs(l1_ssim(shifted, pred, p, 0.2, mask).item()) < 1e-6
    assert l1_ssim(shifted, pred, p, 0.2).item() > 0.01


def test_sdf_terms():
    trunc = 0.1
    t = torch.linspace(0.5, 3.0, 26).expand(3, 26).clone()  # 0.1 apart
    depth = torch.tensor([2.03, 1.57, 0.0])
    sdf = (depth[:, None] - t).clamp(max=trunc)
    sdf[2] = 5.0  # a ray without depth: left out
    assert sdf_terms(t, sdf, depth, trunc).item() == 0.0
    near = (depth[:, None] - t).abs() <= trunc
    near[2] = False
    off = sdf + 0.05 * near  # near-surface samples off by half the truncation: (0.5)^2 there, free space exact
    assert abs(sdf_terms(t, off, depth, trunc).item() - 0.125) < 1e-6  # mean of the free (0) and near (0.25) parts
    assert abs(sdf_terms(t, sdf + 0.05, depth, trunc).item() - 0.25) < 1e-6
    assert sdf_terms(t, sdf, torch.zeros(3), trunc).item() == 0.0


# ---------------------------------------------------------------- bounds


def test_check_bounds():
    lo, hi = torch.zeros(3), torch.ones(3)
    check_bounds(lo, hi, torch.tensor([[0.5, 0.5, 0.5], [0.0, 1.0, 0.2]]))
    with pytest.raises(ConfigError, match="does not contain the cameras"):
        check_bounds(lo, hi, torch.tensor([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]]))
    with pytest.raises(ConfigError, match="x0 < x1"):
        check_bounds(torch.tensor([0.0, 0.0, 1.0]), hi, torch.zeros(0, 3))
    with pytest.raises(ConfigError, match="x0 < x1"):
        check_bounds(torch.tensor([0.0, 2.0, 0.0]), hi, torch.zeros(0, 3))


def test_bounds_from_views():
    K = torch.tensor([[50.0, 0.0, 7.5], [0.0, 50.0, 5.5], [0.0, 0.0, 1.0]])
    depth = torch.full((12, 16), 2.0)
    lo, hi = bounds_from_views([depth], [K], [torch.eye(4)], margin=0.0, stride=1)
    # x = (u - 7.5)/50 * 2 over u in 0..15, y = (v - 5.5)/50 * 2 over v in 0..11, z in {0 (camera), 2}
    assert torch.allclose(lo, torch.tensor([-0.3, -0.22, 0.0]), atol=1e-6)
    assert torch.allclose(hi, torch.tensor([0.3, 0.22, 2.0]), atol=1e-6)
    lo4, hi4 = bounds_from_views([depth], [K], [torch.eye(4)])  # stride 4: u in {0,4,8,12}, v in {0,4,8}; margin 0.2
    assert torch.allclose(lo4, torch.tensor([-0.5, -0.42, -0.2]), atol=1e-6)
    assert torch.allclose(hi4, torch.tensor([0.38, 0.3, 2.2]), atol=1e-6)
    v, u = torch.meshgrid(torch.arange(12.0), torch.arange(16.0), indexing="ij")
    points = torch.stack([(u - 7.5) / 50 * 2, (v - 5.5) / 50 * 2, torch.full_like(u, 2.0)], -1).reshape(-1, 3)
    points = torch.cat([points, torch.zeros(1, 3)])  # and the camera centre
    assert bool(((points >= lo4) & (points <= hi4)).all())
    # a moved camera without depth adds its centre only
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([1.0, -1.0, 3.0])
    lo2, hi2 = bounds_from_views([depth, torch.zeros(12, 16)], [K, K], [torch.eye(4), T], margin=0.0, stride=1)
    assert torch.allclose(lo2, torch.tensor([-0.3, -1.0, 0.0]), atol=1e-6)
    assert torch.allclose(hi2, torch.tensor([1.0, 0.22, 3.0]), atol=1e-6)


# ---------------------------------------------------------------- field


def small_field(**kw):
    return SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 21, geo_resolutions=(0.5, 0.25),
                         app_resolutions=(0.5, 0.25), channels=4, hidden=16, **kw)


def test_field_forward_shapes():
    torch.manual_seed(0)
    p = torch.rand(100, 3)
    with torch.no_grad():
        out = small_field()(p)
        assert set(out) == {"sdf", "rgb", "sem"}
        assert out["sdf"].shape == (100,) and out["rgb"].shape == (100, 3) and out["sem"].shape == (100, 21)
        assert bool(((out["rgb"] >= 0) & (out["rgb"] <= 1)).all())
        out5 = small_field(feature_dim=5, grid="dense", fusion="concat")(p)
        assert out5["feat"].shape == (100, 5) and out5["sdf"].shape == (100,)
    with pytest.raises(ValueError, match="same number of scales"):
        SemanticField([0.0] * 3, [1.0] * 3, 21, geo_resolutions=(0.5,), app_resolutions=(0.5, 0.25))


def test_render_rays_opacity():
    torch.manual_seed(0)
    field = small_field(feature_dim=3)
    R, S = 5, 16
    origins = torch.full((R, 3), 0.1)
    dirs = torch.nn.functional.normalize(torch.rand(R, 3) + 0.1, dim=1)
    t = torch.linspace(0.05, 0.9, S).expand(R, S).clone()
    with torch.no_grad():
        out = render_rays(field, origins, dirs, t)
        assert out["opacity"].shape == (R,) and out["rgb"].shape == (R, 3) and out["sem"].shape == (R, 21)
        assert out["depth"].shape == (R,) and out["feat"].shape == (R, 3) and out["sdf"].shape == (R, S)
        assert bool(((out["opacity"] >= 0) & (out["opacity"] <= 1)).all())
        assert bool(((out["opacity_sem"] >= 0) & (out["opacity_sem"] <= 1)).all())
        # opacity = 1 - exp(-sum sigma_geo), sigma from the sdf in units of sdf_unit
        sigma = torch.sigmoid(-out["sdf"] / 0.01 / field.alpha_geo) / field.alpha_geo
        assert torch.allclose(out["opacity"], 1 - torch.exp(-sigma.sum(1)), atol=1e-5)
        # rendered class probabilities sum to the semantic opacity
        assert torch.allclose(out["sem"].sum(1), out["opacity_sem"], atol=1e-5)
        # sdf at the samples is the field's sdf at the sample points
        pts = origins[:, None] + t[..., None] * dirs[:, None]
        assert torch.allclose(out["sdf"], field(pts.reshape(-1, 3))["sdf"].reshape(R, S), atol=1e-6)


def six_rays_of_16_samples():
    """Six rays from one point into the field's positive octant, 16 sample depths each: (6,3), (6,3), (6,16)."""
    R, S = 6, 16
    origins = torch.full((R, 3), 0.1)
    dirs = torch.nn.functional.normalize(torch.rand(R, 3) + 0.1, dim=1)
    return origins, dirs, torch.linspace(0.05, 0.9, S).expand(R, S).clone()


def test_semantics_can_be_kept_from_moving_the_surface():
    torch.manual_seed(0)
    field = small_field()
    origins, dirs, t = six_rays_of_16_samples()
    outs = {}
    for moves in (True, False):
        field.zero_grad(set_to_none=True)
        out = render_rays(field, origins, dirs, t, sem_moves_surface=moves)
        out["sdf"].retain_grad()
        (-(out["sem"][:, 3].clamp_min(1e-6)).log().mean()).backward()  # a semantic loss alone
        outs[moves] = (out["sem"].detach(), out["sdf"].grad, [p.grad for p in field.sem.parameters()])
    assert torch.allclose(outs[True][0], outs[False][0])  # the same rendering either way
    assert outs[True][1] is not None and float(outs[True][1].abs().max()) > 0  # the paper's way: it moves the SDF
    assert outs[False][1] is None or float(outs[False][1].abs().max()) == 0.0  # detached: it does not
    assert any(g is not None and float(g.abs().max()) > 0 for g in outs[False][2])  # it still trains the features
    assert LossWeights().sem_moves_surface is True


def test_the_semantic_head_can_train_only_its_own_part_of_the_fused_feature():
    torch.manual_seed(0)
    decoders = Decoders(24, 21, feature_dim=5, hidden=16)
    g = torch.randn(40, 24, requires_grad=True)
    shared, own = decoders(g), decoders(g, sem_own=6)
    for key in ("sdf", "rgb", "sem", "feat"):
        assert torch.allclose(shared[key], own[key], atol=1e-6)  # the same values either way
    grads = {}
    for name, out in (("shared", shared), ("own", own)):
        g.grad = None
        decoders.zero_grad(set_to_none=True)
        out["sem"].logsumexp(dim=1).mean().backward(retain_graph=True)  # a semantic loss alone
        grads[name] = (g.grad.clone(), decoders.sem[0].weight.grad.clone())
    assert float(grads["shared"][0][:, 6:].abs().max()) > 0  # the paper's way: it trains every part of g
    assert float(grads["own"][0][:, 6:].abs().max()) == 0.0  # ours: not the parts after the semantic one
    assert torch.allclose(grads["own"][0][:, :6], grads["shared"][0][:, :6], atol=1e-6)
    assert torch.allclose(grads["own"][1], grads["shared"][1], atol=1e-6)  # the head still learns to read all of g


def test_a_semantic_loss_kept_to_its_own_features_leaves_the_geometry_untrained():
    """With concatenation (no attention between types) the semantic loss then reaches no geometry, appearance or
    shape parameter; the paper's way it reaches them all."""
    torch.manual_seed(0)
    field = small_field(fusion="concat")
    origins, dirs, t = six_rays_of_16_samples()
    reached = {}
    for shared in (True, False):
        field.zero_grad(set_to_none=True)
        out = render_rays(field, origins, dirs, t, sem_moves_surface=False, sem_trains_shared=shared)
        (-(out["sem"][:, 3].clamp_min(1e-6)).log().mean()).backward()
        reached[shared] = {part: any(p.grad is not None and float(p.grad.abs().max()) > 0 for p in module.parameters())
                           for part, module in (("geo", field.geo), ("rgb", field.rgb), ("shape", field.shape),
                                                ("sem", field.sem))}
    assert reached[True] == {"geo": True, "rgb": True, "shape": True, "sem": True}
    assert reached[False] == {"geo": False, "rgb": False, "shape": False, "sem": True}
    assert LossWeights().sem_trains_shared is True


def test_two_token_attention_equals_the_softmax_form():
    """K = 2 (the default scales) takes the closed form; it gives what the general softmax over tokens gives, with
    the same gradients."""
    torch.manual_seed(3)
    N, C = 9, 5
    q, k, v = (torch.randn(N, 2, C, dtype=torch.float64, requires_grad=True) for _ in range(3))
    general = weighted_tokens(torch.softmax(token_scores(q, k) / (k * k).sum(-1)[:, None, :], dim=-1), v)
    assert torch.allclose(cross_attention(q, k, v), explicit_cross(q, k, v), atol=1e-10)
    assert torch.allclose(cross_attention(q, k, v), general, atol=1e-10)
    grads = torch.autograd.grad(cross_attention(q, k, v).square().sum(), (q, k, v))
    expected = torch.autograd.grad(general.square().sum(), (q, k, v))
    assert all(torch.allclose(a, b, atol=1e-9) for a, b in zip(grads, expected))
    sa = SelfAttention(C).double()
    x = torch.randn(N, 2, C, dtype=torch.float64, requires_grad=True)
    by_hand = torch.softmax(sa.q(x) @ sa.k(x).transpose(1, 2) / math.sqrt(C), dim=-1) @ sa.v(x)
    assert torch.allclose(sa(x), by_hand, atol=1e-10)
    inputs = (x, sa.q.weight, sa.k.weight, sa.v.weight)  # the K = 2 form rearranges the products: same gradients
    grads = torch.autograd.grad(sa(x).square().sum(), inputs)
    expected = torch.autograd.grad(by_hand.square().sum(), inputs)
    assert all(torch.allclose(a, b, atol=1e-9) for a, b in zip(grads, expected))


def test_decoders_stacked_first_layers_equal_each_head_alone():
    torch.manual_seed(4)
    decoders = Decoders(12, 5, feature_dim=3, hidden=8).double()
    g = torch.randn(7, 12, dtype=torch.float64)
    with torch.no_grad():
        out = decoders(g)
        assert torch.allclose(out["sdf"], decoders.geo(g)[:, 0], atol=1e-12)
        assert torch.allclose(out["rgb"], torch.sigmoid(decoders.rgb(g)), atol=1e-12)
        assert torch.allclose(out["sem"], decoders.sem(g), atol=1e-12)
        assert torch.allclose(out["feat"], decoders.feat(g), atol=1e-12)
        assert set(Decoders(12, 5, hidden=8)(g.float())) == {"sdf", "rgb", "sem"}


def test_rays_whose_surface_lies_beyond_the_box_take_no_part():
    torch.manual_seed(0)
    field = small_field()
    P, p = 2, 3
    R = P * p * p
    dirs = torch.nn.functional.normalize(torch.rand(R, 3) * 0.2 + torch.tensor([0.0, 0.0, 1.0]), dim=1)
    dirs = dirs / dirs[:, 2:3]  # t is the z-depth, as pixel rays are

    def batch(outside_depth: float, outside_rgb: float) -> RayBatch:
        depth = torch.cat([torch.full((p * p,), 0.6), torch.full((p * p,), outside_depth)])
        rgb = torch.cat([torch.full((p * p, 3), 0.5), torch.full((p * p, 3), outside_rgb)])
        probs = torch.full((R, 21), 1.0 / 21)
        return RayBatch(torch.full((R, 3), 0.1), dirs, rgb, depth, probs, torch.ones(R, dtype=torch.long),
                        torch.ones(R, dtype=torch.bool), None, p)

    def terms(b: RayBatch) -> dict[str, float]:
        out = step_losses(field, b, Sampling(stratified=8, surface=4), LossWeights(), torch.Generator().manual_seed(0))
        return {k: float(v.detach()) for k, v in out.items()}

    # the second patch's surface is 5 m away, beyond the 1 m box: its depth and colour do not matter
    far, far_other = terms(batch(5.0, 0.9)), terms(batch(8.0, 0.1))
    assert far == pytest.approx(far_other, rel=1e-6)
    # inside the box the same rays count
    inside = terms(batch(0.7, 0.9))
    assert inside["depth"] != pytest.approx(far["depth"], rel=1e-3)
    assert all(math.isfinite(v) for v in far.values())


def test_grouped_grid_lookup_equals_each_grid_alone():
    torch.manual_seed(0)
    field = SemanticField([0.0, 0.0, 0.0], [2.0, 1.5, 1.0], 5, geo_resolutions=(0.5, 0.2),
                          app_resolutions=(0.5, 0.1), channels=4)
    for grid in field.parameters():
        grid.data.normal_()
    points = torch.rand(300, 3) * torch.tensor([2.4, 1.9, 1.4]) - 0.2  # some outside the box (border values)
    grouped = field.grid_tokens(points)
    alone = (field.geo(points), field.rgb(points), field.sem(points))
    for a, b in zip(grouped, alone):
        assert a.shape == (300, 2, 4)
        assert torch.allclose(a, b, atol=1e-6)
    # the same gradients reach every plane
    weights = [torch.randn(300, 2, 4) for _ in range(3)]
    sum((w * a).sum() for w, a in zip(weights, grouped)).backward()
    first = [p.grad.clone() for p in field.parameters() if p.grad is not None]
    field.zero_grad(set_to_none=True)
    sum((w * a).sum() for w, a in zip(weights, alone)).backward()
    second = [p.grad.clone() for p in field.parameters() if p.grad is not None]
    assert len(first) == len(second) == 6
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(first, second))
    # dense volumes take the one-by-one path and give the same as their own lookup
    dense = SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 5, geo_resolutions=(0.5, 0.25),
                          app_resolutions=(0.5, 0.25), channels=2, grid="dense")
    assert torch.allclose(dense.grid_tokens(points)[2], dense.sem(points), atol=1e-6)



def test_lookups_follow_the_optimisers_updates():
    # fused Adam changes the planes in place without bumping their version: nothing may cache them across steps
    from semmap.neural.optimise import make_optimizer

    torch.manual_seed(0)
    field = small_field()
    points = torch.rand(50, 3)
    optimizer = make_optimizer(field, 0.1, 0.01)
    with torch.no_grad():
        before = field.grid_tokens(points)[1].clone()
    field.grid_tokens(points)[1].square().sum().backward()
    optimizer.step()
    with torch.no_grad():
        after = field.grid_tokens(points)[1]
        assert torch.allclose(after, field.rgb(points), atol=1e-6)
        assert not torch.allclose(after, before)


def test_the_geometry_grids_can_take_their_own_kind(tmp_path):
    """field.geo_grid=planes_product: the geometry grids multiply, appearance and semantics still sum; the checkpoint
    rebuilds the same field and the same outputs."""
    from semmap.neural.checkpoint import load_field, save_field
    from semmap.neural.field import SemanticField

    torch.manual_seed(0)
    field = SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 0.5], 4, channels=2, geo_resolutions=(0.5, 0.25),
                          app_resolutions=(0.5, 0.25), geo_grid="planes_product")
    assert {g.kind for g in field.geo.scales} == {"planes_product"}
    assert {g.kind for t in (field.rgb, field.sem) for g in t.scales} == {"planes"}
    loaded, _ = load_field(save_field(tmp_path / "field.ckpt", field))
    assert {g.kind for g in loaded.geo.scales} == {"planes_product"}
    p = points_in((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), 50, seed=3)
    with torch.no_grad():
        assert torch.allclose(field(p)["sdf"], loaded(p)["sdf"], atol=1e-6)


def test_each_geometry_scale_can_take_its_own_kind(tmp_path):
    """field.geo_grid=[dense, planes]: a coarse volume beside fine planes; the tokens keep their shape, the coarse
    scale is a 3D volume of the box at its resolution, and the checkpoint rebuilds both kinds."""
    from semmap.neural.checkpoint import load_field, save_field
    from semmap.neural.field import SemanticField

    torch.manual_seed(0)
    field = SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 0.5], 4, channels=2, geo_resolutions=(0.5, 0.25),
                          app_resolutions=(0.5, 0.25), geo_grid=["dense", "planes"])
    assert [g.kind for g in field.geo.scales] == ["dense", "planes"]
    assert tuple(field.geo.scales[0].data.shape) == (2, 2, 3, 3)  # (C, z, y, x) vertices of 0.5 m cells
    p = points_in((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), 50, seed=4)
    geo, rgb, sem = field.grid_tokens(p)
    assert geo.shape == rgb.shape == sem.shape == (50, 2, 2)
    loaded, meta = load_field(save_field(tmp_path / "field.ckpt", field))
    assert meta["spec"]["geo_grid"] == ["dense", "planes"]
    assert [g.kind for g in loaded.geo.scales] == ["dense", "planes"]
    with torch.no_grad():
        assert torch.allclose(field(p)["sdf"], loaded(p)["sdf"], atol=1e-6)
    with pytest.raises(ValueError, match="one kind per scale"):
        SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 0.5], 4, channels=2, geo_resolutions=(0.5, 0.25),
                      app_resolutions=(0.5, 0.25), geo_grid=["dense"])


class FoggyWall(SemanticField):
    """The wall z = 2 seen from the origin, its signed distance saturating at +-3.5 cm instead of the truncation
    (as a fitted field's does in free space: the sdf (N,) of 3.5 tanh(gap / 3.5 cm)); grey, one class."""

    def forward(self, points_w):
        gap = 2.0 - points_w[:, 2]
        n = points_w.shape[0]
        return {"sdf": 0.035 * torch.tanh(gap / 0.035), "rgb": torch.full((n, 3), 0.5),
                "sem": torch.zeros(n, 3)}


def test_a_view_renders_the_surface_band_so_free_space_fog_does_not_pull_its_depth_near():
    """The coarse pass finds the wall at 2 m; rendering only the band around it gives the wall's depth to a few
    millimetres, where 16 samples over the whole ray (each in the faint free-space density) render it centimetres
    too near."""
    from semmap.neural.optimise import render_view

    field = FoggyWall([-2.0, -2.0, 0.0], [2.0, 2.0, 2.5], 3, geo_resolutions=(1.0,), app_resolutions=(1.0,),
                      channels=2, hidden=4)
    K = torch.tensor([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]])
    band = render_view(field, K, torch.eye(4), 12, 16, Sampling(surface=8, render_stratified=0))
    fog = render_view(field, K, torch.eye(4), 12, 16, Sampling(surface=8, render_stratified=16))
    assert bool(band["hit"].all()) and bool(fog["hit"].all())
    assert float((band["depth"] - 2.0).abs().max()) < 0.005, band["depth"]
    assert float((fog["depth"] - 2.0).median()) < -0.02, fog["depth"]
    with pytest.raises(ValueError, match="no samples"):
        render_view(field, K, torch.eye(4), 12, 16, Sampling(surface=0, render_stratified=0))


def test_reused_stacks_concatenate_once_per_block_and_never_across_steps(monkeypatch):
    """Inside reused_stacks() lookups that need no gradient to the planes (no_grad, or planes frozen as tracking's
    frozen() leaves them) reuse one concatenation of the plane sets and give the same features; a lookup that
    trains the planes concatenates afresh (its gradient reaches them); after the block, an optimizer step shows."""
    from semmap.neural import grids
    from semmap.neural.optimise import make_optimizer
    from semmap.neural.tracking import frozen

    torch.manual_seed(0)
    field = small_field()
    points = torch.rand(50, 3)
    with torch.no_grad():
        plain = field.grid_tokens(points)
    made = []
    cat = torch.cat

    def counting_cat(tensors, *args, **kwargs):
        made.append(len(tensors))
        return cat(tensors, *args, **kwargs)

    monkeypatch.setattr(grids.torch, "cat", counting_cat)
    with grids.reused_stacks(), torch.no_grad():
        first = field.grid_tokens(points)
        second = field.grid_tokens(points)
    reused = len(made)
    with frozen(field):  # gradients on (to the pose, in tracking), the planes frozen: reused as well
        assert grids._REUSED is not None
        third = field.grid_tokens(points.clone().requires_grad_())
    frozen_made = len(made) - reused
    with grids.reused_stacks():
        field.grid_tokens(points)[1].square().sum().backward()  # trains the planes: no reuse
    trained = len(made) - reused - frozen_made
    monkeypatch.undo()
    assert grids._REUSED is None
    # geometry, colour and semantics share the 0.5 m and the 0.25 m plane shapes: two groups of three sets, one
    # concatenation each per block, however many lookups the block makes
    assert made == [3] * 6 and reused == frozen_made == trained == 2
    for a, b, c, d in zip(plain, first, second, third):
        assert torch.equal(a, b) and torch.equal(a, c) and torch.equal(a, d.detach())
    assert all(g.data.grad is not None and g.data.grad.abs().sum() > 0 for g in field.rgb.scales)
    optimizer = make_optimizer(field, 0.1, 0.01)
    optimizer.step()
    with grids.reused_stacks(), torch.no_grad():
        after = field.grid_tokens(points)[1]
        assert torch.allclose(after, field.rgb(points), atol=1e-6) and not torch.allclose(after, plain[1])

class TiltedWall(SemanticField):
    """The plane z = 2 + 0.3 x seen from the origin, coloured and classed by position, so every pixel differs."""

    def forward(self, points_w):
        x, y, z = points_w.unbind(dim=1)
        sdf = ((2.0 + 0.3 * x - z) / 1.044).clamp(-0.06, 0.06)
        rgb = torch.stack([torch.sigmoid(x), torch.sigmoid(y), torch.sigmoid(x * y)], dim=1)
        return {"sdf": sdf, "rgb": rgb, "sem": torch.stack([x, y, -x - y], dim=1)}


def test_a_view_renders_the_same_in_any_chunk_of_rays():
    """render_view's chunks of rays (the last one partial) give the image one chunk gives: rays are independent."""
    from semmap.neural.optimise import render_view

    field = TiltedWall([-2.0, -2.0, 0.0], [2.0, 2.0, 3.0], 3, geo_resolutions=(1.0,), app_resolutions=(1.0,),
                       channels=2, hidden=4)
    K = torch.tensor([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]])
    sampling = Sampling(coarse=32, surface=8)
    whole = render_view(field, K, torch.eye(4), 12, 16, sampling, chunk=12 * 16)
    assert bool(whole["hit"].all())
    assert float(whole["depth"].std()) > 0.05 and float(whole["rgb"].std()) > 0.01  # pixels differ
    for chunk in (7, 64):
        parts = render_view(field, K, torch.eye(4), 12, 16, sampling, chunk=chunk)
        for key, value in whole.items():
            assert torch.allclose(parts[key].float(), value.float(), atol=1e-6), key
