"""torchvision's ResNet-50 as a dilated segmentation backbone (output stride 8), as in PSPNet-50."""

from __future__ import annotations

import torchvision
from torch import Tensor, nn


class ResNet50Backbone(nn.Module):
    """(B,in_channels,H,W) -> {'out': (B,2048,H/8,W/8), 'aux': (B,1024,H/8,W/8)}.

    Modules keep torchvision's names (conv1, bn1, layer1..layer4), so torchvision's state dicts load as they are.
    """

    def __init__(self, in_channels: int = 4):
        super().__init__()
        net = torchvision.models.resnet50(weights=None, replace_stride_with_dilation=[False, True, True])
        self.conv1 = net.conv1 if in_channels == 3 else nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False)
        self.bn1, self.relu, self.maxpool = net.bn1, net.relu, net.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = net.layer1, net.layer2, net.layer3, net.layer4
        self.out_channels = 2048
        self.aux_channels = 1024

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        aux = self.layer3(self.layer2(self.layer1(x)))
        return {"out": self.layer4(aux), "aux": aux}
