"""ONNX export: dynamic batch / height / width, parity with onnxruntime on random inputs and real frames."""

import math

import pytest
import torch
from torch import nn

from conftest import shared_path
from semmap.data.nyu import NYUDataset
from semmap.data.transforms import normalize_rgbd
from semmap.export.onnx import compare, dynamic_dims, export_onnx, ort_session
from semmap.models import mobilenet_rgbd, pspnet_mobilenet_v2, pspnet_resnet50
from semmap.models.inference import Predictor


def lively(net: nn.Module, seed: int = 0) -> nn.Module:
    """Random batch-norm statistics and a classifier scaled so the logits span about +-10 (not ~0.01)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
                m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
                m.weight.copy_(torch.rand(m.num_features, generator=g) + 0.5)
                m.bias.copy_(torch.randn(m.num_features, generator=g) * 0.1)
        net.eval()
        scale = 10.0 / net(torch.rand(1, net.in_channels, 64, 64, generator=g) * 2 - 1).abs().max()
        classifier = [m for m in net.head.modules() if isinstance(m, nn.Conv2d)][-1]
        classifier.weight.mul_(scale)
        classifier.bias.mul_(scale)
    return net


def real_inputs(seven_scenes, size=None) -> list[torch.Tensor]:
    frames = [seven_scenes[0], seven_scenes[49], NYUDataset(shared_path("nyudv2_multitask_refinenet"))[0]]
    inputs = []
    for f in frames:
        x = normalize_rgbd(f.rgb, f.depth, 10.0)[None]
        inputs.append(x if size is None else torch.nn.functional.interpolate(x, size=size, mode="bilinear"))
    return inputs


@pytest.mark.parametrize("builder", [lambda: mobilenet_rgbd(width_mult=0.5), lambda: pspnet_mobilenet_v2(aux=True)],
                         ids=["mobilenet_rgbd_w05", "pspnet_mbv2"])
def test_onnx_matches_pytorch_on_random_and_real_frames(builder, tmp_path, seven_scenes):
    torch.manual_seed(0)
    predictor = Predictor(lively(builder())).eval()
    path = export_onnx(predictor, tmp_path / "model.onnx", torch.zeros(1, 4, 64, 96))  # traced at another size
    assert dynamic_dims(path)["rgbd"] == ["batch", 4, "height", "width"]
    assert dynamic_dims(path)["logits"][0] == "batch" and dynamic_dims(path)["logits"][2:] == ["height", "width"]
    session = ort_session(path, threads=2)
    g = torch.Generator().manual_seed(1)
    random = [torch.rand(2, 4, 120, 160, generator=g) * 2 - 1, torch.rand(1, 4, 97, 131, generator=g) * 2 - 1]
    for inputs in (random, real_inputs(seven_scenes)):
        result = compare(predictor, session, inputs)
        assert result["max_abs_diff"] < 1e-4, result
        assert result["argmax_agreement"] >= 0.999
        assert min(r["max_abs_logit"] for r in result["per_input"]) > 1.0  # the test compares real signal
    assert [r["shape"] for r in result["per_input"]][0] == [1, 4, 480, 640]
    out = session.run(["logits"], {"rgbd": random[0].numpy()})[0]
    assert out.shape == (2, 21, 120, 160) and (out[:, 1:].argmax(axis=1) + 1).min() >= 1
    assert (out[:, 0] == -1e4).all()  # class 0 is never predicted in the exported graph either


@pytest.mark.slow
def test_pspnet50_onnx_parity(tmp_path, seven_scenes):
    torch.manual_seed(0)
    predictor = Predictor(lively(pspnet_resnet50())).eval()
    path = export_onnx(predictor, tmp_path / "model.onnx", torch.zeros(1, 4, 64, 64))
    result = compare(predictor, ort_session(path), real_inputs(seven_scenes, size=(96, 128))[:1], float64=True)
    assert result["max_abs_diff"] < 1e-4 and result["argmax_agreement"] >= 0.999
    assert result["reference"] == "pytorch float64" and result["float32"]["max_abs_diff"] < 1e-3
    assert result["torch_float32_vs_float64"] > 0  # PyTorch's float32 run is itself off the exact value


def test_a_failed_export_leaves_no_file(tmp_path):
    class Broken(nn.Module):
        def forward(self, x):
            raise RuntimeError("cannot trace")

    with pytest.raises(RuntimeError):
        export_onnx(Broken(), tmp_path / "model.onnx", torch.zeros(1, 4, 8, 8))
    assert list(tmp_path.iterdir()) == []


def test_export_task_refuses_a_checkpoint_that_records_no_class_set_for_its_count(tmp_path):
    from semmap.errors import DataError
    from semmap.models import save_segmenter
    from semmap.tasks import export_onnx
    from helpers import compose_cfg

    path = save_segmenter(mobilenet_rgbd(width_mult=0.25, num_classes=14), tmp_path / "c14.ckpt", max_depth=10.0)
    cfg = compose_cfg("evaluate", ["task=export_onnx", f"ckpt_path={path}", "task.frames=0"], tmp_path)
    with pytest.raises(DataError, match="c14.ckpt: is a model of 14 classes that records no class set"):
        export_onnx.run(cfg, tmp_path)
    assert not (tmp_path / "model.onnx").exists()


def test_non_finite_logits_never_compare_as_equal(tmp_path):
    """NaN compares false with everything: a NaN network must not give a max diff of 0 (a pass)."""
    net = mobilenet_rgbd(width_mult=0.25)
    with torch.no_grad():
        net.head.classifier.bias[5] = float("nan")
    predictor = Predictor(net).eval()
    session = ort_session(export_onnx(predictor, tmp_path / "model.onnx", torch.zeros(1, 4, 32, 32)), threads=1)
    x = torch.rand(1, 4, 32, 40) * 2 - 1
    for float64 in (False, True):
        result = compare(predictor, session, [x, x], float64=float64)
        assert math.isnan(result["max_abs_diff"]) and math.isnan(result["float32"]["max_abs_diff"])
        assert math.isnan(result["per_input"][0]["max_abs_diff"])
        assert result["non_finite"] == {"pytorch": 2 * 32 * 40, "onnxruntime": 2 * 32 * 40}  # class 5, each pixel


def test_export_task_refuses_a_network_whose_logits_overflow_and_writes_nothing(tmp_path):
    from semmap.errors import DataError
    from semmap.models import save_segmenter
    from semmap.tasks import export_onnx as task
    from helpers import compose_cfg

    net = mobilenet_rgbd(width_mult=0.25)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.fill_(100.0)  # finite weights, activations x100 per layer: inf, then NaN
    path = save_segmenter(net, tmp_path / "overflow.ckpt", max_depth=10.0)
    (tmp_path / "out").mkdir()
    cfg = compose_cfg("evaluate", ["task=export_onnx", f"ckpt_path={path}", "task.frames=0",
                                   "task.random_shapes=[[1,32,40]]", "task.trace_size=[32,40]"], tmp_path / "out")
    with pytest.raises(DataError, match=r"overflow.ckpt: the network gives NaN/inf logits \(\d+ values\) on the "
                                        r"random inputs"):
        task.run(cfg, tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []  # no model.onnx, no report, no temporary file
