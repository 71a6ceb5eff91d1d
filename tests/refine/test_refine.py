"""Dense CRF: the fast PyTorch backend against pydensecrf (lattice, inference, labels, accuracy), bad input."""

from __future__ import annotations

import numpy as np
import pydensecrf.densecrf as dcrf
import pytest
import torch
import torch.nn.functional as F

from conftest import shared_path
from semmap.errors import ConfigError, SemmapError
from semmap.refine import FastDenseCRF, PyDenseCRF, labels, probabilities, upsample_logits
from semmap.refine.fast import mean_field
from semmap.refine.kernels import dense_kernel
from semmap.refine.lattice import build_lattice, gaussian_filter
from semmap.refine.synthetic import coarse_probs, edge_band


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def rgb_uint8(frame) -> torch.Tensor:
    return (frame.rgb.permute(1, 2, 0) * 255).round().to(torch.uint8)


def accuracy(pred: torch.Tensor, label: torch.Tensor) -> float:
    keep = label > 0
    return float((pred == label)[keep].float().mean())


# --- the lattice and the mean-field update, against pydensecrf's generic DenseCRF -------------------------

@pytest.mark.parametrize("dim", [2, 3, 5])
def test_mean_field_matches_pydensecrf_on_arbitrary_features(dim):
    rng = np.random.default_rng(dim)
    n, classes, weight = 3000, 4, 4.0
    features = (rng.random((dim, n)) * 8).astype(np.float32)
    unary = (-np.log(rng.dirichlet(np.ones(classes), n).T)).astype(np.float32)
    kernel = dense_kernel(torch.from_numpy(features.T.copy()))
    for iterations in (1, 3):
        crf = dcrf.DenseCRF(n, classes)
        crf.setUnaryEnergy(np.ascontiguousarray(unary))
        crf.addPairwiseEnergy(features, compat=weight)
        expected = np.asarray(crf.inference(iterations))
        q = mean_field(torch.from_numpy(np.exp(-unary.T)), [(kernel, weight)], iterations)
        np.testing.assert_allclose(q.numpy().T, expected, atol=2e-5)


@pytest.mark.parametrize("dim", [2, 5])
def test_lattice_filter_approximates_the_unit_gaussian(dim):
    g = torch.Generator().manual_seed(dim)
    features = torch.rand(3000, dim, generator=g) * 6
    values = torch.rand(3000, 1, generator=g)
    out = gaussian_filter(build_lattice(features), values)[:, 0]
    dist2 = torch.cdist(features, features) ** 2
    corr = {s: float(torch.corrcoef(torch.stack([out, (torch.exp(-dist2 / (2 * s * s)) @ values)[:, 0]]))[0, 1])
            for s in (0.8, 1.0, 1.25)}
    assert corr[1.0] > 0.97 and corr[1.0] > corr[0.8] and corr[1.0] > corr[1.25]
    # the point itself is included: an isolated point keeps part of its own value, a far one gets nothing
    alone = gaussian_filter(build_lattice(torch.tensor([[0.0] * dim, [50.0] * dim])), torch.tensor([[1.0], [0.0]]))
    assert alone[0, 0] > 0.1 and alone[1, 0] == 0


# --- I = 0 ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [FastDenseCRF, PyDenseCRF])
def test_zero_iterations_is_the_upsampled_output_unchanged(make):
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(21, 12, 16, generator=g) * 3  # a 1/8 output of a 96x128 frame
    probs = probabilities(upsample_logits(logits, (96, 128)))
    rgb = torch.randint(0, 256, (96, 128, 3), dtype=torch.uint8, generator=g)
    refined = make(iterations=0)(probs, rgb)
    assert torch.equal(refined, probs)
    assert torch.equal(labels(refined), labels(probs))
    assert torch.equal(labels(probs), F.interpolate(logits[None], size=(96, 128), mode="bilinear",
                                                    align_corners=False)[0, 1:].argmax(0) + 1)


# --- the full CRF on frames: agreement and accuracy ----------------------------------------------------

def compare_backends(frames, iterations=(1, 3, 5), downsample=2, **params):
    """Per I: fraction of pixels with the same refined label, and both accuracy gains over I = 0."""
    out = {}
    for I in iterations:
        fast = FastDenseCRF(iterations=I, downsample=downsample, **params)
        ref = PyDenseCRF(iterations=I, **params)
        same = total = 0
        gains = {"fast": [], "ref": []}
        for probs, rgb, label in frames:
            lf, lr = labels(fast(probs, rgb)), labels(ref(probs, rgb))
            same += int((lf == lr).sum())
            total += lf.numel()
            if label is not None:
                base = accuracy(labels(probs), label)
                gains["fast"].append(accuracy(lf, label) - base)
                gains["ref"].append(accuracy(lr, label) - base)
        out[I] = {"agreement": same / total, **{k: float(np.mean(v)) if v else None for k, v in gains.items()}}
    return out


@pytest.mark.slow
def test_both_backends_raise_accuracy_and_agree_on_synthetic_frames(synthetic):
    frames = []
    for i in (30, 150):
        frame = synthetic[i]
        frames.append((coarse_probs(frame.label, seed=i), rgb_uint8(frame), frame.label))
    result = compare_backends(frames)
    for I, r in result.items():
        assert r["agreement"] >= 0.97, (I, r)
        assert r["fast"] > 0 and r["ref"] > 0, (I, r)
        assert abs(r["fast"] - r["ref"]) <= 0.005, (I, r)
    assert result[5]["ref"] > 0.02  # the blurred, corrupted edges are largely repaired


@pytest.mark.slow
def test_backends_agree_on_real_nyu_frames():
    from semmap.data.nyu import NYUDataset

    dataset = NYUDataset(shared_path("nyudv2_multitask_refinenet"))
    frames = [(coarse_probs(f.label, seed=3), rgb_uint8(f), f.label) for f in dataset]
    result = compare_backends(frames, iterations=(5,))
    assert result[5]["agreement"] >= 0.97, result
    assert abs(result[5]["fast"] - result[5]["ref"]) <= 0.005, result


def colour_regions(rgb: torch.Tensor, k: int = 6) -> torch.Tensor:
    """A stand-in label map for a real unlabelled image: its pixels clustered by colour into classes 1..k."""
    import cv2

    small = cv2.resize(rgb.numpy(), (rgb.shape[1] // 4, rgb.shape[0] // 4), interpolation=cv2.INTER_AREA)
    data = small.reshape(-1, 3).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
    cv2.setRNGSeed(0)
    _, assignment, _ = cv2.kmeans(data, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
    label = assignment.reshape(small.shape[:2]).astype(np.int64) + 1
    label = cv2.resize(label.astype(np.uint8), (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
    return torch.from_numpy(label.astype(np.int64))


@pytest.mark.slow
def test_downsampled_mean_field_keeps_99_percent_of_pydensecrfs_labels_on_real_vga_frames(seven_scenes):
    """The default fast path (crf.downsample=2) against pydensecrf on real 640x480 colour, as the speed issue
    asks (>= 99% agreement), and the every-pixel path as good as identical."""
    frames = []
    for i in (10, 40):
        rgb = rgb_uint8(seven_scenes[i])
        frames.append((coarse_probs(colour_regions(rgb), seed=i), rgb, None))
    assert frames[0][1].shape == (480, 640, 3)
    coarse = compare_backends(frames, iterations=(1, 5))
    assert coarse[1]["agreement"] >= 0.99 and coarse[5]["agreement"] >= 0.99, coarse
    exact = compare_backends(frames, iterations=(5,), downsample=1)
    assert exact[5]["agreement"] >= 0.999, exact
    assert exact[5]["agreement"] > coarse[5]["agreement"]


def test_downsampled_mean_field_handles_sizes_that_are_not_multiples_of_the_step(synthetic):
    frame = synthetic[7]
    label = frame.label[:119, :157]
    probs, rgb = coarse_probs(label, seed=1), rgb_uint8(frame)[:119, :157].contiguous()
    exact = FastDenseCRF(iterations=3, downsample=1)(probs, rgb)
    base = labels(probs)
    for step in (2, 3, 4):
        out = FastDenseCRF(iterations=3, downsample=step)(probs, rgb)
        assert out.shape == probs.shape and torch.allclose(out.sum(0), torch.ones(119, 157), atol=1e-5)
        agree = float((labels(out) == labels(exact)).float().mean())
        assert agree > 0.97, (step, agree)
        assert accuracy(labels(out), label) > accuracy(base, label)


def test_compiled_lattice_is_the_tensor_lattice(seven_scenes):
    from semmap.refine.kernels import bilateral_features
    from semmap.refine.lattice import build_lattice_tensors, group_points

    rgb = rgb_uint8(seven_scenes[20])
    g = torch.Generator().manual_seed(4)
    cases = [(bilateral_features(rgb, 80.0, 13.0), rgb.shape[1]), (torch.rand(4000, 3, generator=g) * 7, 0),
             (torch.rand(4000, 2, generator=g) * 30, 0)]
    for features, row in cases:
        compiled, tensors = build_lattice(features, row), build_lattice_tensors(features)
        assert abs(compiled.num_points - tensors.num_points) <= max(2, tensors.num_points // 10000)
        torch.testing.assert_close(compiled.weights, tensors.weights, atol=2e-5, rtol=0)
        values = torch.rand(features.shape[0], 3, generator=g)
        a, b = gaussian_filter(compiled, values), gaussian_filter(tensors, values)
        relative = ((a - b).abs() / b.abs().clamp(min=1e-3)).flatten()
        assert float(relative.quantile(0.999)) < 1e-4, float(relative.max())
    flat = torch.randint(1, 50, (5000,), generator=g, dtype=torch.int32)
    order, bags = group_points(flat, 60)
    assert torch.equal(order.long(), torch.sort(flat, stable=True).indices)
    assert torch.equal(bags.long()[1:], torch.cumsum(torch.bincount(flat, minlength=61)[:-1], 0)[:60])


@pytest.mark.parametrize("largest", [5.0, 200.0])
def test_last_step_product_is_the_softmax_of_log_probs_plus_messages(largest):
    from semmap.refine.fast import product_normalise

    g = torch.Generator().manual_seed(int(largest))
    probs = torch.softmax(torch.randn(21, 1000, generator=g) * 4, 0)
    messages = torch.rand(1000, 21, generator=g) * largest
    expected = torch.softmax(probs.clamp(1e-5, 1).log() + messages.t(), 0)
    for compiled in (True, False):  # the CPU's loop, and the tensor operations other devices run
        out = product_normalise(probs.contiguous(), messages.clone(), compiled=compiled)
        torch.testing.assert_close(out, expected, atol=1e-6, rtol=1e-4)


def test_mean_field_updates_are_the_same_compiled_and_as_tensor_operations(seven_scenes):
    from semmap.refine.kernels import bilateral_features, spatial_features

    rgb = rgb_uint8(seven_scenes[8])[:120, :160].contiguous()
    probs = coarse_probs(colour_regions(rgb), seed=5).reshape(21, -1).t().contiguous()
    kernels = [(dense_kernel(spatial_features(120, 160, 3.0)), 3.0),
               (dense_kernel(bilateral_features(rgb, 80.0, 13.0), row=160), 10.0)]
    for iterations in (1, 4):
        compiled = mean_field(probs, kernels, iterations, compiled=True)
        tensors = mean_field(probs, kernels, iterations, compiled=False)
        torch.testing.assert_close(compiled, tensors, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_backends_agree_on_real_7scenes_frames_with_synthetic_unaries(seven_scenes):
    frames = []
    for i in (0, 49):
        rgb = rgb_uint8(seven_scenes[i])
        frames.append((coarse_probs(colour_regions(rgb), seed=i), rgb, None))
    for params in ({}, {"bilateral_sxy": 40.0, "bilateral_srgb": 5.0, "bilateral_compat": 6.0,
                        "gaussian_sxy": 1.5, "gaussian_compat": 1.0}):
        result = compare_backends(frames, iterations=(5,), **params)
        assert result[5]["agreement"] >= 0.97, (params, result)


def test_coarse_probs_are_a_blurred_corrupted_version_of_the_labels(synthetic):
    label = synthetic[0].label
    probs = coarse_probs(label, seed=0)
    assert probs.shape == (21, *label.shape)
    assert torch.allclose(probs.sum(0), torch.ones(label.shape), atol=1e-5)
    pred = labels(probs)
    near = edge_band(label, 6) & (label > 0)
    far = ~edge_band(label, 6) & (label > 0)
    assert accuracy(pred[far], label[far]) > 0.95 > accuracy(pred[near], label[near])


def test_fast_backend_reuses_the_spatial_kernel_and_runs_without_either_term():
    g = torch.Generator().manual_seed(1)
    probs = torch.softmax(torch.randn(5, 40, 50, generator=g), 0)
    rgb = torch.randint(0, 256, (40, 50, 3), dtype=torch.uint8, generator=g)
    crf = FastDenseCRF(iterations=2)
    first = crf(probs, rgb)
    assert crf.spatial_kernel(40, 50) is crf.spatial_kernel(40, 50)
    assert torch.allclose(crf(probs, rgb), first)
    none = FastDenseCRF(iterations=3, gaussian_compat=0, bilateral_compat=0)(probs, rgb)
    assert torch.allclose(none, probs.clamp(1e-5, 1) / probs.clamp(1e-5, 1).sum(0), atol=1e-6)
    ref = PyDenseCRF(iterations=2, gaussian_compat=0)(probs, rgb)
    exact = FastDenseCRF(iterations=2, gaussian_compat=0, downsample=1)
    assert torch.allclose(exact(probs, rgb), ref, atol=2e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_fast_backend_on_gpu_matches_cpu(synthetic):
    frame = synthetic[10]
    probs, rgb = coarse_probs(frame.label), rgb_uint8(frame)
    cpu = FastDenseCRF(iterations=5)(probs, rgb)
    gpu = FastDenseCRF(iterations=5, device="cuda")(probs.cuda(), rgb.cuda())
    assert gpu.is_cuda
    assert float((labels(gpu.cpu()) == labels(cpu)).float().mean()) > 0.999


# --- bad input ----------------------------------------------------------------------------------------

@pytest.fixture
def small():
    g = torch.Generator().manual_seed(2)
    return torch.softmax(torch.randn(21, 24, 32, generator=g), 0), torch.zeros(24, 32, 3, dtype=torch.uint8)


@pytest.mark.parametrize("make", [FastDenseCRF, PyDenseCRF])
def test_bad_inputs_are_clear_errors(make, small):
    probs, rgb = small
    crf = make(iterations=1)
    with pytest.raises(SemmapError, match="do not sum to one"):
        crf(probs * 0.5, rgb)
    with pytest.raises(SemmapError, match="not probabilities.*logits"):
        crf(torch.randn(21, 24, 32) * 5, rgb)
    nan = probs.clone()
    nan[3, 5, 7] = float("nan")
    with pytest.raises(SemmapError, match="NaN.*y=5, x=7"):
        crf(nan, rgb)
    with pytest.raises(SemmapError, match="32x24.*upsample"):
        crf(probs, torch.zeros(12, 16, 3, dtype=torch.uint8))
    with pytest.raises(SemmapError, match="uint8"):
        crf(probs, torch.zeros(24, 32, 3))
    with pytest.raises(SemmapError, match=r"\(C,H,W\)"):
        crf(probs[0], rgb)


@pytest.mark.parametrize("make", [FastDenseCRF, PyDenseCRF])
@pytest.mark.parametrize("iterations", [-1, 6, 2.5, True, None, "many", float("nan")])
def test_iterations_outside_0_to_5_are_config_errors(make, iterations):
    with pytest.raises(ConfigError) as error:
        make(iterations=iterations)
    assert str(error.value) == f"crf.iterations must be a whole number in 0..5, got {iterations}"


@pytest.mark.parametrize("param, value", [("bilateral_srgb", 0.0), ("gaussian_sxy", -1.0),
                                          ("bilateral_compat", -2.0), ("bilateral_sxy", float("nan")),
                                          ("gaussian_sxy", None), ("bilateral_compat", "strong")])
def test_bad_kernel_parameters_are_config_errors(param, value):
    with pytest.raises(ConfigError, match=param):
        FastDenseCRF(**{param: value})
    with pytest.raises(ConfigError, match=param):
        PyDenseCRF(**{param: value})


def test_nan_logits_are_an_error():
    logits = torch.zeros(21, 4, 4)
    logits[2, 1, 1] = float("nan")
    with pytest.raises(SemmapError, match="NaN"):
        probabilities(upsample_logits(logits, (32, 32)))


def test_fast_backend_threads_option_is_scoped_and_checked(small):
    import numba

    probs, rgb = small
    threads, compiled = torch.get_num_threads(), numba.get_num_threads()
    other = FastDenseCRF(iterations=2, threads=threads + 1)(probs, rgb)
    assert torch.get_num_threads() == threads and numba.get_num_threads() == compiled  # restored
    assert torch.allclose(other, FastDenseCRF(iterations=2)(probs, rgb), atol=1e-6)
    with pytest.raises(ConfigError, match="crf.threads"):
        FastDenseCRF(threads=0)
    for bad in (0, 5, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="crf.downsample"):
            FastDenseCRF(downsample=bad)


def test_kernel_widths_too_small_for_the_lattice_are_a_config_error():
    probs = torch.softmax(torch.randn(3, 240, 320), 0)
    rgb = torch.randint(0, 256, (240, 320, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    with pytest.raises(ConfigError, match="too small"):
        FastDenseCRF(iterations=1, bilateral_sxy=0.05, bilateral_srgb=0.05)(probs, rgb)


def test_last_step_gather_plan_is_the_same_compiled_and_as_tensor_operations(seven_scenes):
    """The CPU builds the downsampled path's last gather in a compiled loop; other devices use tensor operations
    (plan_tensors): both plans must be the same."""
    from semmap.refine.fast import coarse_points
    from semmap.refine.kernels import (Messages, bilateral_features, dense_kernel, plan_compiled, plan_tensors,
                                       spatial_features, subset_kernel)

    rgb = rgb_uint8(seven_scenes[3])[:101, :153].contiguous()  # sizes that are not multiples of the step
    H, W = rgb.shape[:2]
    for step in (2, 3):
        h, w = -(-H // step), -(-W // step)
        bilateral = subset_kernel(bilateral_features(rgb, 80.0, 13.0), coarse_points(H, W, step), row=W)
        spatial = dense_kernel(spatial_features(h, w, 3.0 / step))
        messages = Messages([(spatial, 3.0), (bilateral.kernel, 10.0)])
        for b, s in (((bilateral, 10.0, messages.rows[1]), (spatial, 3.0, 0)),
                     ((None, 0.0, 0), (spatial, 3.0, 0)), ((bilateral, 10.0, messages.rows[1]), (None, 0.0, 0))):
            index_c, weights_c = plan_compiled((H, W), step, b, s)
            index_t, weights_t = plan_tensors((H, W), step, b, s)
            assert torch.equal(index_c, index_t)
            torch.testing.assert_close(weights_c, weights_t, rtol=1e-5, atol=1e-7)
