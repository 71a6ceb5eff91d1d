"""Segmentation heads: 1x1 classifier, PSPNet's pyramid pooling module and head, auxiliary FCN head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semmap.models.layers import adaptive_avg_pool2d, conv_bn_relu


class ClassifierHead(nn.Module):
    """A 1x1 convolution to class scores: (B,C,h,w) -> (B,num_classes,h,w)."""

    def __init__(self, in_channels: int, num_classes: int, dropout: float = 0.0):
        super().__init__()
        self.dropout = nn.Dropout2d(dropout) if dropout > 0 else nn.Identity()
        self.classifier = nn.Conv2d(in_channels, num_classes, 1)

    def forward(self, x: Tensor) -> Tensor:
        return self.classifier(self.dropout(x))


class PyramidPooling(nn.Module):
    """Average-pool to each bin size, 1x1 reduce (BN, ReLU), upsample bilinearly, concatenate with the input.

    (B,C,h,w) -> (B, C + len(bins) * reduced, h, w); reduced defaults to C // len(bins).
    """

    def __init__(self, in_channels: int, bins=(1, 2, 3, 6), reduced: int | None = None):
        super().__init__()
        self.bins = tuple(int(b) for b in bins)
        reduced = reduced or in_channels // len(self.bins)
        self.stages = nn.ModuleList(conv_bn_relu(in_channels, reduced, 1) for _ in self.bins)
        self.out_channels = in_channels + reduced * len(self.bins)

    def forward(self, x: Tensor) -> Tensor:
        size = x.shape[-2:]
        pooled = [F.interpolate(stage(adaptive_avg_pool2d(x, b)), size=size, mode="bilinear", align_corners=False)
                  for b, stage in zip(self.bins, self.stages)]
        return torch.cat([x, *pooled], dim=1)


class PSPHead(nn.Module):
    """Pyramid pooling, a 3x3 conv-BN-ReLU, dropout and a 1x1 classifier: (B,C,h,w) -> (B,num_classes,h,w)."""

    def __init__(self, in_channels: int, num_classes: int, channels: int = 512, bins=(1, 2, 3, 6),
                 dropout: float = 0.1):
        super().__init__()
        self.ppm = PyramidPooling(in_channels, bins)
        self.bottleneck = conv_bn_relu(self.ppm.out_channels, channels, 3)
        self.classifier = ClassifierHead(channels, num_classes, dropout)

    def forward(self, x: Tensor) -> Tensor:
        return self.classifier(self.bottleneck(self.ppm(x)))


class AuxHead(nn.Module):
    """The auxiliary (deep supervision) head: 3x3 conv-BN-ReLU, dropout, 1x1 classifier."""

    def __init__(self, in_channels: int, num_classes: int, channels: int = 256, dropout: float = 0.1):
        super().__init__()
        self.conv = conv_bn_relu(in_channels, channels, 3)
        self.classifier = ClassifierHead(channels, num_classes, dropout)

    def forward(self, x: Tensor) -> Tensor:
        return self.classifier(self.conv(x))
