"""Segmenter builders: output shapes and strides, parameter counts, dilation, backbone weights from a file."""

import math

import pytest
import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from semmap.errors import ConfigError, DataError
from semmap.models import mobilenet_rgbd, pspnet_mobilenet_v2, pspnet_resnet50
from semmap.models.layers import adaptive_avg_pool2d, dilate_to_output_stride
from semmap.models.mobilenet_v1 import MobileNetV1Backbone

BUILDERS = [
    (mobilenet_rgbd, {"width_mult": 1.0}),
    (mobilenet_rgbd, {"width_mult": 0.5}),
    (mobilenet_rgbd, {"width_mult": 0.35}),
    (pspnet_mobilenet_v2, {"aux": True}),
    (pspnet_mobilenet_v2, {"in_channels": 3}),
    (pspnet_resnet50, {}),
]


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize("builder,kwargs", BUILDERS, ids=lambda v: getattr(v, "__name__", str(v)))
@pytest.mark.parametrize("size", [(64, 64), (72, 100), (97, 131)])
def test_logits_at_one_eighth_of_any_input_size(builder, kwargs, size):
    torch.manual_seed(0)
    net = builder(**kwargs).eval()
    x = torch.randn(2, net.in_channels, *size)
    with torch.no_grad():
        y = net(x)
        train = net.forward_train(x)
    assert y.shape == (2, 21, math.ceil(size[0] / 8), math.ceil(size[1] / 8))
    assert torch.isfinite(y).all()
    assert ("aux" in train) == bool(kwargs.get("aux", builder is pspnet_resnet50))
    if "aux" in train:
        assert train["aux"].shape == y.shape


def test_mobilenet_full_resolution_output_is_80_by_60():
    net = mobilenet_rgbd(width_mult=0.5).eval()
    with torch.no_grad():
        assert net(torch.zeros(1, 4, 480, 640)).shape == (1, 21, 60, 80)


def test_parameter_counts_in_the_expected_range():
    # MobileNet v1 w=1.0 has 3.2M parameters without its classifier (4.2M with the 1000-way FC layer).
    w1 = mobilenet_rgbd(width_mult=1.0)
    assert 3.15e6 < n_params(w1.backbone) < 3.25e6
    assert n_params(w1.head) == 1024 * 21 + 21
    w05 = mobilenet_rgbd(width_mult=0.5)  # width multiplier shrinks parameters ~ quadratically
    assert 0.75e6 < n_params(w05.backbone) < 0.90e6
    mbv2 = pspnet_mobilenet_v2(in_channels=3)  # torchvision's features without the last 1x1 conv: 1.81M
    assert n_params(mbv2.backbone) == n_params(torchvision.models.mobilenet_v2().features[:18])
    r50 = pspnet_resnet50(in_channels=3, aux=False)
    assert 23.4e6 < n_params(r50.backbone) < 23.6e6
    assert n_params(r50) > 8 * n_params(mbv2)  # the paper's point: far smaller than PSPNet-50


def test_mobilenet_strides_and_dilations_follow_the_paper():
    convs = [m for m in MobileNetV1Backbone(1.0).features.modules()
             if isinstance(m, nn.Conv2d) and m.kernel_size[0] == 3]
    assert len(convs) == 14  # first conv + 13 depthwise
    assert [c.stride[0] for c in convs] == [2, 1, 2, 1, 2, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    assert [c.dilation[0] for c in convs] == [1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 4]
    assert all(c.padding[0] == c.dilation[0] for c in convs)
    assert not any(isinstance(m, (nn.AdaptiveAvgPool2d, nn.AvgPool2d, nn.Linear))
                   for m in MobileNetV1Backbone(1.0).modules())
    assert all(isinstance(block[0][1], nn.BatchNorm2d) for block in MobileNetV1Backbone(1.0).features[1:])


def test_dilation_keeps_the_receptive_field_of_a_strided_net():
    # A strided 1-D-like chain: removing strides and dilating keeps every output tap on the same input pixels.
    strided = nn.Sequential(nn.Conv2d(1, 1, 3, 2, 1, bias=False), nn.Conv2d(1, 1, 3, 2, 1, bias=False),
                            nn.Conv2d(1, 1, 3, 1, 1, bias=False))
    for conv in strided:
        nn.init.constant_(conv.weight, 1.0)
    dilated = dilate_to_output_stride(nn.Sequential(*[nn.Conv2d(1, 1, 3, c.stride, 1, bias=False) for c in strided]), 2)
    for conv in dilated:
        nn.init.constant_(conv.weight, 1.0)
    x = torch.randn(1, 1, 32, 32)
    a, b = strided(x), dilated(x)
    assert b.shape[-1] == 2 * a.shape[-1]
    assert torch.allclose(b[..., 2:-2:2, 2:-2:2], a[..., 1:-1, 1:-1], atol=1e-4)  # interior, same taps


@pytest.mark.parametrize("size", [(7, 9), (60, 80), (28, 28), (5, 3), (61, 83)])
@pytest.mark.parametrize("bins", [1, 2, 3, 6])
def test_adaptive_pool_equals_torch(size, bins):
    x = torch.randn(2, 3, *size)
    assert torch.allclose(adaptive_avg_pool2d(x, bins), F.adaptive_avg_pool2d(x, bins), atol=1e-6)


def test_mobilenet_backbone_weights_widen_rgb_to_rgbd(tmp_path):
    rgb = mobilenet_rgbd(width_mult=0.5, in_channels=3)
    with torch.no_grad():
        for p in rgb.backbone.parameters():
            p.normal_()
    torch.save(rgb.backbone.state_dict(), tmp_path / "w.pt")
    rgbd = mobilenet_rgbd(width_mult=0.5, in_channels=4, backbone_weights=str(tmp_path / "w.pt"))
    w3, w4 = rgb.backbone.features[0][0].weight, rgbd.backbone.features[0][0].weight
    assert w4.shape[1] == 4
    assert torch.equal(w4[:, :3], w3)
    assert torch.allclose(w4[:, 3], w3.mean(dim=1))
    rest = [k for k in rgb.backbone.state_dict() if k != "features.0.0.weight"]
    assert all(torch.equal(rgb.backbone.state_dict()[k], rgbd.backbone.state_dict()[k]) for k in rest)


def test_torchvision_mobilenet_v2_state_dict_loads_into_pspnet(tmp_path):
    torch.manual_seed(1)
    reference = torchvision.models.mobilenet_v2(weights=None)  # same layout as torchvision's ImageNet file
    torch.save(reference.state_dict(), tmp_path / "mobilenet_v2.pth")
    net = pspnet_mobilenet_v2(in_channels=3, backbone_weights=str(tmp_path / "mobilenet_v2.pth")).eval()
    reference.eval()
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():  # the dilated backbone sees the same weights: compare a block before any dilation
        assert torch.allclose(net.backbone.features[:7](x), reference.features[:7](x), atol=1e-5)
    rgbd = pspnet_mobilenet_v2(in_channels=4, backbone_weights=str(tmp_path / "mobilenet_v2.pth"))
    w = reference.features[0][0].weight
    assert torch.allclose(rgbd.backbone.features[0][0].weight[:, 3], w.mean(dim=1))


@pytest.mark.slow
def test_torchvision_resnet50_state_dict_loads_into_pspnet50(tmp_path):
    reference = torchvision.models.resnet50(weights=None)
    torch.save(reference.state_dict(), tmp_path / "resnet50.pth")
    net = pspnet_resnet50(backbone_weights=str(tmp_path / "resnet50.pth"))
    assert torch.equal(net.backbone.layer4[2].conv3.weight, reference.layer4[2].conv3.weight)
    assert torch.allclose(net.backbone.conv1.weight[:, 3], reference.conv1.weight.mean(dim=1))


def test_bad_backbone_weights_are_clear_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        mobilenet_rgbd(backbone_weights=str(tmp_path / "absent.pt"))
    (tmp_path / "junk.pt").write_bytes(b"not a weights file")
    with pytest.raises(DataError, match="junk.pt.*cannot be read"):
        mobilenet_rgbd(backbone_weights=str(tmp_path / "junk.pt"))
    torch.save(torchvision.models.mobilenet_v2().state_dict(), tmp_path / "other.pth")
    with pytest.raises(DataError, match="other.pth.*missing"):
        mobilenet_rgbd(backbone_weights=str(tmp_path / "other.pth"))
    torch.save(mobilenet_rgbd(width_mult=0.5).backbone.state_dict(), tmp_path / "w05.pt")
    with pytest.raises(DataError, match="w05.pt.*wrong shape"):
        mobilenet_rgbd(width_mult=1.0, backbone_weights=str(tmp_path / "w05.pt"))


def test_bad_model_settings_are_config_errors():
    with pytest.raises(ConfigError, match="in_channels must be 3 \\(RGB\\) or 4 \\(RGB-D\\), got 5"):
        mobilenet_rgbd(in_channels=5)
    with pytest.raises(ConfigError, match="num_classes must be at least 2, got 1"):
        pspnet_mobilenet_v2(num_classes=1)
    with pytest.raises(ConfigError, match="width_mult must be positive, got -1.0"):
        mobilenet_rgbd(width_mult=-1)
    with pytest.raises(ConfigError, match="width_mult must be positive, got 0"):
        MobileNetV1Backbone(0)


def test_checkpoint_with_arguments_the_builder_refuses_is_a_data_error(tmp_path):
    from semmap.models import load_segmenter, save_segmenter

    path = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "m.ckpt", max_depth=10.0)
    checkpoint = torch.load(path, weights_only=True)
    checkpoint["semmap"]["kwargs"]["width_mult"] = -1.0  # a value the builder refuses
    torch.save(checkpoint, path)
    with pytest.raises(DataError, match="m.ckpt: holds arguments that mobilenet_rgbd does not accept "
                                        "\\(width_mult must be positive, got -1.0\\)"):
        load_segmenter(path)
