"""Label sources with known answers: ground truth (clean and noisy), files, the segmenter and its inference loop."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from semmap.data.transforms import normalize_rgbd
from semmap.errors import ConfigError, DataError
from semmap.labels import (FileLabels, GroundTruthLabels, NoisyGroundTruthLabels, SegmenterLabels, segment,
                           segment_frame)
from semmap.models import mobilenet_rgbd, predict_logits, save_segmenter
from semmap.models.inference import feature_channels, predict_logits_and_features
from semmap.types import Intrinsics, LabelPrediction, RGBDFrame
from semmap.utils.probabilities import check_probabilities

from helpers import Frames

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make_frame(h=48, w=64, label=True) -> RGBDFrame:
    gen = torch.Generator().manual_seed(1)
    return RGBDFrame(rgb=torch.rand(3, h, w, generator=gen), depth=torch.rand(1, h, w, generator=gen) * 2 + 0.5,
                     K=Intrinsics(60.0, 60.0, (w - 1) / 2, (h - 1) / 2, w, h).K, T_wc=torch.eye(4, dtype=torch.float64),
                     label=torch.randint(0, 21, (h, w), generator=gen) if label else None, frame_id="7", scene="s")


def assert_prediction(pred, shape, features=None):
    """A LabelPrediction of the frame's grid: probs (21,H,W) float32, labelled (H,W) bool, features as given."""
    assert isinstance(pred, LabelPrediction)
    assert pred.probs.shape == (21, *shape) and pred.probs.dtype == torch.float32
    assert pred.labelled.shape == shape and pred.labelled.dtype == torch.bool
    if features is None:
        assert pred.features is None
    else:
        assert pred.features.shape == (features, *shape) and pred.features.dtype == torch.float32


# -- ground truth ------------------------------------------------------------------------------------------------------
def test_ground_truth_and_noisy_labels():
    frame = make_frame(120, 160)
    pred = GroundTruthLabels()(frame)
    assert_prediction(pred, (120, 160))
    probs, labelled = pred.probs, pred.labelled
    assert torch.equal(probs.argmax(0)[labelled], frame.label[labelled]) and torch.equal(labelled, frame.label > 0)
    sp = NoisyGroundTruthLabels("salt_pepper", 0.3, seed=4)(frame)
    assert_prediction(sp, (120, 160))
    assert torch.equal(sp.labelled, labelled)
    changed = (sp.probs.argmax(0) != frame.label)[labelled].float().mean()
    assert 0.25 < float(changed) < 0.31  # 0.3 of the pixels, 1 in 20 of them redrawn to the same class
    again = NoisyGroundTruthLabels("salt_pepper", 0.3, seed=4)(frame)
    assert torch.equal(sp.probs, again.probs)
    gauss = NoisyGroundTruthLabels("gaussian", 0.3, seed=4)(frame)
    assert_prediction(gauss, (120, 160))
    check_probabilities(gauss.probs[:, labelled], dim=0)
    assert float((gauss.probs.argmax(0) != frame.label)[labelled].float().mean()) > 0.05
    with pytest.raises(ConfigError):
        NoisyGroundTruthLabels("speckle", 0.1)
    with pytest.raises(ConfigError, match="needs ground-truth labels"):
        GroundTruthLabels()(make_frame(label=False))


# -- files -------------------------------------------------------------------------------------------------------------
def test_file_labels_read_and_refuse(tmp_path):
    frame = make_frame()
    (tmp_path / "s").mkdir()
    probs = torch.softmax(torch.randn(21, 48, 64), 0)
    np.save(tmp_path / "s" / "7.npy", probs.numpy())
    source = FileLabels(tmp_path)
    pred = source(frame)
    assert_prediction(pred, (48, 64))
    assert torch.allclose(pred.probs, probs) and bool(pred.labelled.all())
    np.save(tmp_path / "s" / "7.npy", (probs * 1.5).numpy())
    with pytest.raises(DataError, match=r"7\.npy.*sum to one"):
        source(frame)
    np.save(tmp_path / "s" / "7.npy", probs[:, :40].numpy())
    with pytest.raises(DataError, match="expected \\(21, 48, 64\\)"):
        source(frame)
    with pytest.raises(DataError, match="no prediction file"):
        source(frame.with_(frame_id="8"))
    with pytest.raises(ConfigError):
        FileLabels(None).check()


def test_file_labels_read_png_class_ids(tmp_path):
    frame = make_frame()
    label = frame.label.numpy().astype(np.uint8)
    cv2.imwrite(str(tmp_path / "7.png"), label)  # <path>/<frame_id>.png, without the scene folder
    pred = FileLabels(tmp_path)(frame)
    assert_prediction(pred, (48, 64))
    assert torch.equal(pred.labelled, frame.label > 0)
    assert torch.equal(pred.probs.argmax(0)[pred.labelled], frame.label[pred.labelled])
    assert torch.equal(pred.probs.sum(0), torch.ones(48, 64))
    cv2.imwrite(str(tmp_path / "7.png"), np.full((48, 64), 30, np.uint8))
    with pytest.raises(DataError, match="label values up to 30"):
        FileLabels(tmp_path)(frame)


# -- the segmenter -----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return mobilenet_rgbd(width_mult=0.25).eval()


@pytest.fixture(scope="module")
def ckpt(net, tmp_path_factory):
    return save_segmenter(net, tmp_path_factory.mktemp("labels") / "m.ckpt", max_depth=8.0)


def reference_probs(net, frame, max_depth):
    """softmax(predict_logits) of the plain net on the plain (NCHW) input: what the sources must give."""
    return predict_logits(net, normalize_rgbd(frame.rgb, frame.depth, max_depth)[None])[0].softmax(0)


def test_segmenter_labels_are_the_networks_softmax(net, ckpt):
    frame = make_frame()
    source = SegmenterLabels(str(ckpt))
    pred = source(frame)
    assert_prediction(pred, (48, 64))
    assert bool(pred.labelled.all()) and source.max_depth == 8.0 and source.width == 0.25
    assert torch.allclose(pred.probs, reference_probs(net, frame, 8.0), atol=1e-6)
    assert (pred.probs[0] == 0).all()
    with pytest.raises(ConfigError, match="needs ckpt_path"):
        SegmenterLabels(None)(frame)


def test_segmenter_labels_return_features_only_when_asked(net, ckpt):
    frame = make_frame()
    plain = SegmenterLabels(str(ckpt))(frame)
    pred = SegmenterLabels(str(ckpt), features=True)(frame)
    assert_prediction(pred, (48, 64), features=feature_channels(net))
    assert feature_channels(net) == 256  # make_divisible(1024 * 0.25)
    assert torch.equal(pred.probs, plain.probs)  # asking for features leaves the probabilities as they are
    rgbd = normalize_rgbd(frame.rgb, frame.depth, 8.0)[None]
    _, expected = predict_logits_and_features(net, rgbd)
    assert torch.allclose(pred.features, expected[0], atol=1e-5)
    assert pred.features.is_contiguous()


def test_segmenter_labels_refine_only_with_crf_iterations(net, ckpt):
    frame = make_frame()
    calls = []

    def refine(probs, rgb):
        calls.append((tuple(probs.shape), rgb.dtype, rgb.shape))
        return torch.full_like(probs, 1 / 21)

    assert torch.equal(SegmenterLabels(str(ckpt), refine, iterations=0)(frame).probs,
                       SegmenterLabels(str(ckpt))(frame).probs) and not calls
    pred = SegmenterLabels(str(ckpt), refine, iterations=2)(frame)
    assert calls == [((21, 48, 64), np.uint8, (48, 64, 3))]
    assert torch.equal(pred.probs, torch.full((21, 48, 64), 1 / 21)) and pred.features is None


def test_segment_runs_the_network_over_the_chosen_frames_in_order(net, synthetic):
    frames = Frames(synthetic, [0, 70, 140])
    out = list(segment(net, frames, [2, 0], max_depth=10.0))
    assert [s.index for s in out] == [2, 0]
    assert [s.frame.frame_id for s in out] == [frames[2].frame_id, frames[0].frame_id]
    for s in out:
        assert s.probs.shape == (21, 480, 640) and s.probs.dtype == torch.float32 and s.features is None
        assert s.ms > 0 and torch.allclose(s.probs, reference_probs(net, s.frame, 10.0), atol=1e-6)
    assert len(list(segment(net, frames, max_depth=10.0))) == 3  # every frame by default
    single = segment_frame(net, frames[2], max_depth=10.0, features=True)
    assert single.index is None and torch.equal(single.probs, out[0].probs)
    assert single.features.shape == (256, 480, 640)
    with pytest.raises(DataError, match=r"scene0000_00.*depth.*non-finite"):
        list(segment(net, Frames(synthetic, [0, 1], corrupt=1), max_depth=10.0))


def test_the_segmenter_config_builds_the_source(ckpt, tmp_path):
    from hydra.utils import instantiate

    from helpers import compose_cfg

    cfg = compose_cfg("evaluate", ["task=maps", "labels=segmenter", f"ckpt_path={ckpt}"], tmp_path)
    source = instantiate(cfg.labels.source)
    assert isinstance(source, SegmenterLabels) and source.features is False
    cfg = compose_cfg("evaluate", ["task=maps", "labels=segmenter", f"ckpt_path={ckpt}", "labels.features=true"],
                      tmp_path)
    assert instantiate(cfg.labels.source).features is True


def test_segmenter_labels_refuse_a_checkpoint_of_another_class_count(tmp_path):
    path = save_segmenter(mobilenet_rgbd(width_mult=0.25, num_classes=10), tmp_path / "c10.ckpt", max_depth=8.0)
    with pytest.raises(DataError, match=r"c10.ckpt: is a model of 10 classes that records no class set"):
        SegmenterLabels(str(path))


def test_non_finite_logits_are_blamed_on_the_checkpoint_not_the_frame(tmp_path):
    from torch import nn

    from semmap.models import load_segmenter

    net = mobilenet_rgbd(width_mult=0.25)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.fill_(100.0)  # finite weights whose activations overflow to inf, then NaN
    path = save_segmenter(net, tmp_path / "overflow.ckpt", max_depth=8.0)
    frame = make_frame()
    assert bool(torch.isfinite(frame.depth).all())
    message = rf"overflow.ckpt: the network gives NaN/inf logits on frame {frame.scene}/{frame.frame_id} "
    with pytest.raises(DataError, match=message):
        SegmenterLabels(str(path))(frame)
    with pytest.raises(DataError, match=message):
        list(segment(load_segmenter(path)[0], [frame], max_depth=8.0))
    with pytest.raises(DataError, match=r"^the segmenter: the network gives NaN/inf logits"):
        segment_frame(net.eval(), frame, max_depth=8.0)  # a net not loaded from a file


def test_predicted_labels_equal_argmax_over_classes_1_to_c_for_any_class_axis():
    from semmap.utils.probabilities import predicted_labels

    g = torch.Generator().manual_seed(3)
    probs = torch.softmax(torch.randn(2, 21, 30, 40, generator=g), 1)
    probs[0, :, 0, 0] = 0.0
    probs[0, 4, 0, 0] = probs[0, 9, 0, 0] = 0.5  # a tie goes to the lower class, as argmax's
    probs[1, 0, 5, 5] = 1.0  # unlabelled never wins
    for dim, moved in ((1, probs), (-3, probs), (-1, probs.permute(0, 2, 3, 1))):
        out = predicted_labels(moved, dim=dim)
        assert torch.equal(out, moved.narrow(dim, 1, 20).argmax(dim=dim) + 1)
    assert int(predicted_labels(probs, dim=1)[0, 0, 0]) == 4
    assert int(predicted_labels(probs, dim=1)[1, 5, 5]) != 0
