"""Full-resolution inference and checkpoints: predict_logits contract, safe loading, clear errors."""

import os
import pickle

import pytest
import torch
import torch.nn.functional as F

from semmap.data.transforms import normalize_rgbd
from semmap.errors import ConfigError, DataError
from semmap.models import (load_segmenter, mobilenet_rgbd, predict_labels, predict_logits, pspnet_mobilenet_v2,
                           pspnet_resnet50, save_segmenter)
from semmap.models.inference import (UNLABELLED_LOGIT, feature_channels, final_classifier,
                                     predict_logits_and_features)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return mobilenet_rgbd(width_mult=0.5).eval()


def test_predict_logits_upsamples_bilinearly_and_never_predicts_class_0(net):
    rgbd = torch.rand(2, 4, 90, 124) * 2 - 1
    logits = predict_logits(net, rgbd)
    assert logits.shape == (2, 21, 90, 124)
    with torch.no_grad():
        coarse = net(rgbd)
    expected = F.interpolate(coarse, size=(90, 124), mode="bilinear", align_corners=False)
    assert torch.allclose(logits[:, 1:], expected[:, 1:], atol=1e-6)
    assert (logits[:, 0] == UNLABELLED_LOGIT).all()
    probs = logits.softmax(dim=1)
    assert (probs[:, 0] == 0).all()
    labels = logits.argmax(dim=1)
    assert labels.min() >= 1
    assert torch.equal(labels, predict_labels(net, rgbd))


def backbone_out(model, rgbd):
    return model.backbone(rgbd)["out"]


def psp_bottleneck(model, rgbd):
    return model.head.bottleneck(model.head.ppm(backbone_out(model, rgbd)))


@pytest.mark.parametrize("build, channels, penultimate", [
    (lambda: mobilenet_rgbd(width_mult=0.5), 512, backbone_out),  # make_divisible(1024 w) channels
    (lambda: pspnet_mobilenet_v2(head_channels=96), 96, psp_bottleneck),  # the 3x3 conv after pyramid pooling
    (lambda: pspnet_resnet50(aux=False, head_channels=64), 64, psp_bottleneck),
], ids=["mobilenet_rgbd", "pspnet_mobilenet_v2", "pspnet_resnet50"])
def test_features_are_the_classifiers_input_at_the_input_size(build, channels, penultimate):
    torch.manual_seed(0)
    model = build().eval()
    rgbd = torch.rand(1, 4, 45, 62) * 2 - 1
    logits, features = predict_logits_and_features(model, rgbd)
    assert feature_channels(model) == channels
    assert features.shape == (1, channels, 45, 62) and features.dtype == torch.float32
    assert torch.equal(logits, predict_logits(model, rgbd))
    with torch.no_grad():  # the penultimate layer at 1/8, by hand: the final 1x1 classifier turns it into the logits
        coarse = penultimate(model, rgbd)
        assert torch.allclose(final_classifier(model)(coarse), model(rgbd))
    expected = F.interpolate(coarse, size=(45, 62), mode="bilinear", align_corners=False)
    assert torch.allclose(features, expected, atol=1e-6)
    assert not any(m._forward_pre_hooks for m in model.modules())  # the capture leaves no hook behind


def test_features_need_a_classifier_head():
    with pytest.raises(ConfigError, match="no ClassifierHead"):
        predict_logits_and_features(torch.nn.Conv2d(4, 21, 1), torch.zeros(1, 4, 16, 16))


def test_real_frame_through_predict_logits(net, seven_scenes):
    frame = seven_scenes[0]
    rgbd = normalize_rgbd(frame.rgb, frame.depth, 10.0)[None]
    labels = predict_labels(net, rgbd)
    assert labels.shape == (1, 480, 640) and labels.min() >= 1 and labels.max() <= 20


def test_bad_inputs_are_clear_errors(net):
    with pytest.raises(ConfigError, match="needs 4 input channels"):
        predict_logits(net, torch.zeros(1, 3, 32, 32))
    bad = torch.zeros(1, 4, 32, 32)
    bad[0, 3, 5, 5] = float("nan")
    with pytest.raises(ConfigError, match="non-finite"):
        predict_logits(net, bad)
    with pytest.raises(ConfigError, match="batch"):
        predict_logits(net, torch.zeros(4, 32, 32))


def test_rgb_model_reads_the_first_three_channels():
    torch.manual_seed(0)
    rgb_net = pspnet_mobilenet_v2(in_channels=3).eval()
    rgbd = torch.randn(1, 4, 48, 64)
    assert torch.equal(predict_logits(rgb_net, rgbd), predict_logits(rgb_net, rgbd[:, :3]))


def test_checkpoint_round_trip(net, tmp_path):
    path = save_segmenter(net, tmp_path / "m.ckpt", max_depth=8.0, image_size=(240, 320))
    loaded, meta = load_segmenter(path)
    assert not loaded.training
    assert meta["arch"] == "mobilenet_rgbd" and meta["num_classes"] == 21 and meta["in_channels"] == 4
    assert meta["max_depth"] == 8.0 and meta["image_size"] == [240, 320] and meta["kwargs"]["width_mult"] == 0.5
    x = torch.randn(1, 4, 40, 56)
    assert torch.equal(predict_logits(net, x), predict_logits(loaded, x))


def test_bad_checkpoints_are_clear_errors(net, tmp_path):
    with pytest.raises(DataError, match="absent.ckpt: checkpoint not found"):
        load_segmenter(tmp_path / "absent.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"\x00garbage")
    with pytest.raises(DataError, match="junk.ckpt: cannot be read"):
        load_segmenter(tmp_path / "junk.ckpt")
    torch.save({"state_dict": net.state_dict()}, tmp_path / "foreign.ckpt")
    with pytest.raises(DataError, match="foreign.ckpt: is not a semmap segmenter"):
        load_segmenter(tmp_path / "foreign.ckpt")
    # metadata says w=1.0 but the weights are w=0.5: another model's weights
    payload = torch.load(save_segmenter(net, tmp_path / "m.ckpt", max_depth=10.0), weights_only=True)
    payload["semmap"]["kwargs"]["width_mult"] = 1.0
    torch.save(payload, tmp_path / "mismatch.ckpt")
    with pytest.raises(DataError, match="mismatch.ckpt: weights do not fit the mobilenet_rgbd"):
        load_segmenter(tmp_path / "mismatch.ckpt")
    payload["semmap"]["builder"] = "os.system"
    torch.save(payload, tmp_path / "evil_builder.ckpt")
    with pytest.raises(DataError, match="unknown model builder 'os.system'"):
        load_segmenter(tmp_path / "evil_builder.ckpt")
    with pytest.raises(DataError, match="m.ckpt: is a model with num_classes=21, expected 14"):
        load_segmenter(tmp_path / "m.ckpt", num_classes=14)


class _Payload:
    def __reduce__(self):
        return (os.mkdir, (os.environ["SEMMAP_TEST_MARKER"],))


def test_pickled_code_in_a_checkpoint_is_never_run(tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.setenv("SEMMAP_TEST_MARKER", str(marker))
    with open(tmp_path / "evil.ckpt", "wb") as f:
        pickle.dump({"state_dict": {}, "semmap": _Payload()}, f, protocol=2)
    with pytest.raises(DataError, match="evil.ckpt: cannot be read"):
        load_segmenter(tmp_path / "evil.ckpt")
    assert not marker.exists()
