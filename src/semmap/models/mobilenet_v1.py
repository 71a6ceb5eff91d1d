"""RGB-D MobileNet v1: depthwise-separable layers with width multiplier, dilated to output stride 8."""

from __future__ import annotations

from torch import Tensor, nn

from semmap.errors import ConfigError
from semmap.models.layers import conv_bn_relu, dilate_to_output_stride, make_divisible

# (output channels, stride) of the 13 depthwise-separable layers of MobileNet v1 (Howard et al. 2017).
V1_LAYERS = ((64, 1), (128, 2), (128, 1), (256, 2), (256, 1), (512, 2),
             (512, 1), (512, 1), (512, 1), (512, 1), (512, 1), (1024, 2), (1024, 1))


def separable(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
    """Depthwise 3x3 conv-BN-ReLU then pointwise 1x1 conv-BN-ReLU."""
    return nn.Sequential(conv_bn_relu(in_ch, in_ch, 3, stride, groups=in_ch), conv_bn_relu(in_ch, out_ch, 1))


class MobileNetV1Backbone(nn.Module):
    """MobileNet v1 without average pooling and classifier: (B,in_channels,H,W) -> {'out': (B,C,H/8,W/8)}.

    The last two strided layers (the 6th and 12th separable layer) run at stride 1; the layers after the
    first are atrous with dilation 2 and those after the second with dilation 4.
    """

    def __init__(self, width_mult: float = 1.0, in_channels: int = 4, output_stride: int = 8):
        super().__init__()
        if width_mult <= 0:
            raise ConfigError(f"width_mult must be positive, got {width_mult}")
        channels = make_divisible(32 * width_mult)
        layers = [conv_bn_relu(in_channels, channels, 3, 2)]
        for out, stride in V1_LAYERS:
            out = make_divisible(out * width_mult)
            layers.append(separable(channels, out, stride))
            channels = out
        self.features = dilate_to_output_stride(nn.Sequential(*layers), output_stride)
        self.out_channels = channels
        self.aux_channels = None

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        return {"out": self.features(x)}
