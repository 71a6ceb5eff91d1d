"""Keyword-only builders of the shipped segmenters (torchvision style); configs call them through _target_."""

from __future__ import annotations

from semmap.errors import ConfigError
from semmap.models.heads import AuxHead, ClassifierHead, PSPHead
from semmap.models.mobilenet_v1 import MobileNetV1Backbone
from semmap.models.mobilenet_v2 import MobileNetV2Backbone
from semmap.models.resnet import ResNet50Backbone
from semmap.models.segmenter import Segmenter
from semmap.models.weights import load_backbone_weights

__all__ = ["mobilenet_rgbd", "pspnet_mobilenet_v2", "pspnet_resnet50"]


def _spec(name: str, **kwargs) -> dict:
    return {"builder": f"{__name__}.{name}", "kwargs": kwargs}


def _check(num_classes: int, in_channels: int) -> None:
    if num_classes < 2:
        raise ConfigError(f"num_classes must be at least 2, got {num_classes}")
    if in_channels not in (3, 4):
        raise ConfigError(f"in_channels must be 3 (RGB) or 4 (RGB-D), got {in_channels}")


def mobilenet_rgbd(*, width_mult: float = 1.0, in_channels: int = 4, num_classes: int = 21,
                   backbone_weights: str | None = None) -> Segmenter:
    """RGB-D MobileNet v1 (width multiplier w, output stride 8) with a 1x1 classifier."""
    _check(num_classes, in_channels)
    backbone = MobileNetV1Backbone(float(width_mult), in_channels)
    if backbone_weights:
        load_backbone_weights(backbone, backbone_weights)
    return Segmenter(backbone, ClassifierHead(backbone.out_channels, num_classes), None,
                     num_classes=num_classes, in_channels=in_channels,
                     spec=_spec("mobilenet_rgbd", width_mult=float(width_mult), in_channels=in_channels,
                                num_classes=num_classes))


def _pspnet(name: str, backbone, in_channels: int, num_classes: int, aux: bool, aux_channels: int,
            head_channels: int, backbone_weights: str | None) -> Segmenter:
    """A backbone (output stride 8) under the pyramid pooling head, with an optional auxiliary head."""
    if backbone_weights:
        load_backbone_weights(backbone, backbone_weights)
    aux_head = AuxHead(backbone.aux_channels, num_classes, channels=aux_channels) if aux else None
    return Segmenter(backbone, PSPHead(backbone.out_channels, num_classes, channels=head_channels), aux_head,
                     num_classes=num_classes, in_channels=in_channels,
                     spec=_spec(name, in_channels=in_channels, num_classes=num_classes, aux=bool(aux),
                                head_channels=head_channels))


def pspnet_mobilenet_v2(*, in_channels: int = 4, num_classes: int = 21, aux: bool = False, head_channels: int = 256,
                        backbone_weights: str | None = None) -> Segmenter:
    """MobileNetV2-PSPNet: torchvision's MobileNetV2 features (output stride 8), pyramid pooling, 3x3 conv, classifier."""
    _check(num_classes, in_channels)
    return _pspnet("pspnet_mobilenet_v2", MobileNetV2Backbone(in_channels), in_channels, num_classes, aux, 128,
                   head_channels, backbone_weights)


def pspnet_resnet50(*, in_channels: int = 4, num_classes: int = 21, aux: bool = True, head_channels: int = 512,
                    backbone_weights: str | None = None) -> Segmenter:
    """PSPNet-50: dilated ResNet-50 (output stride 8) with the same pyramid pooling head (the paper's reference)."""
    _check(num_classes, in_channels)
    return _pspnet("pspnet_resnet50", ResNet50Backbone(in_channels), in_channels, num_classes, aux, 256,
                   head_channels, backbone_weights)
