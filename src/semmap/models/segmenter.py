"""A segmenter is a backbone returning named features plus a head; logits come out at 1/8 resolution."""

from __future__ import annotations

from torch import Tensor, nn


class Segmenter(nn.Module):
    """(B,in_channels,H,W) normalised RGB-D -> logits (B,num_classes,ceil(H/8),ceil(W/8)).

    spec: {'builder': dotted name of the builder in semmap.models.builders, 'kwargs': its arguments} — what a
    checkpoint stores to rebuild the same architecture. aux_head (optional) is used only in training.
    """

    output_stride = 8

    def __init__(self, backbone: nn.Module, head: nn.Module, aux_head: nn.Module | None = None, *,
                 num_classes: int, in_channels: int, spec: dict):
        super().__init__()
        self.backbone, self.head, self.aux_head = backbone, head, aux_head
        self.num_classes, self.in_channels = int(num_classes), int(in_channels)
        self.spec = spec

    @property
    def arch(self) -> str:
        return self.spec["builder"].rsplit(".", 1)[-1]

    def forward(self, x: Tensor) -> Tensor:
        return self.head(self.backbone(x)["out"])

    def forward_train(self, x: Tensor) -> dict[str, Tensor]:
        """{'out': logits} and, when the model has an auxiliary head, {'aux': auxiliary logits}, both at 1/8."""
        features = self.backbone(x)
        result = {"out": self.head(features["out"])}
        if self.aux_head is not None:
            result["aux"] = self.aux_head(features["aux"])
        return result
