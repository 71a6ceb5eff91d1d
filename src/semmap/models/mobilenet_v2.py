"""torchvision's MobileNetV2 features as a segmentation backbone, dilated to output stride 8."""

from __future__ import annotations

import torchvision
from torch import Tensor, nn

from semmap.models.layers import dilate_to_output_stride

AUX_LAYER = 13  # last 96-channel block: the auxiliary head's input


class MobileNetV2Backbone(nn.Module):
    """(B,in_channels,H,W) -> {'out': (B,320,H/8,W/8), 'aux': (B,96,H/8,W/8)}.

    `features` holds torchvision's blocks 0..17 under their torchvision names (the final 1x1 conv to 1280
    channels is dropped), so torchvision's state dicts load as they are.
    """

    def __init__(self, in_channels: int = 4, output_stride: int = 8):
        super().__init__()
        features = torchvision.models.mobilenet_v2(weights=None).features[:18]
        if in_channels != 3:
            old = features[0][0]
            features[0][0] = nn.Conv2d(in_channels, old.out_channels, old.kernel_size, old.stride, old.padding,
                                       bias=False)
        self.features = dilate_to_output_stride(features, output_stride)
        self.out_channels = 320
        self.aux_channels = 96

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        aux = None
        for i, block in enumerate(self.features):
            x = block(x)
            if i == AUX_LAYER:
                aux = x
        return {"out": x, "aux": aux}
