"""Full-resolution logits from a segmenter: bilinear upsampling of the 1/8 output, class 0 never predicted."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semmap.classes import UNLABELLED
from semmap.errors import ConfigError

# Class 0 (unlabelled) gets this logit instead of the network's: finite, so differences stay finite (ONNX parity),
# and low enough that softmax gives it probability exactly 0 in float32 and argmax never picks it.
UNLABELLED_LOGIT = -1.0e4


class Predictor(nn.Module):
    """rgbd (B,4,H,W) normalised (semmap.data.transforms.normalize_rgbd) -> logits (B,num_classes,H,W).

    The network's 1/8 logits are upsampled bilinearly (align_corners=False) to the input size and class 0's
    logit is replaced by UNLABELLED_LOGIT. A 3-channel (RGB) network reads the first three channels. This
    module is what ONNX export writes.
    """

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        self.in_channels = int(getattr(net, "in_channels", 4))

    def forward(self, rgbd: Tensor) -> Tensor:
        logits = self.net(rgbd[:, : self.in_channels])
        logits = F.interpolate(logits, size=rgbd.shape[-2:], mode="bilinear", align_corners=False)
        return torch.cat([torch.full_like(logits[:, :1], UNLABELLED_LOGIT), logits[:, 1:]], dim=1)


def check_input(net: nn.Module, rgbd: Tensor) -> None:
    """Refuse inputs the network cannot read: wrong rank, too few channels, non-finite values."""
    need = int(getattr(net, "in_channels", 4))
    if rgbd.ndim != 4:
        raise ConfigError(f"the segmenter takes a batch (B,C,H,W), got a tensor of shape {tuple(rgbd.shape)}")
    if rgbd.shape[1] < need:
        raise ConfigError(f"the segmenter needs {need} input channels ({'RGB-D' if need == 4 else 'RGB'}), "
                          f"got {rgbd.shape[1]}")
    if not bool(torch.isfinite(rgbd).all()):
        raise ConfigError("the segmenter input holds non-finite values (NaN or inf depth?)")


def predict_logits(net: nn.Module, rgbd: Tensor) -> Tensor:
    """rgbd (B,4,H,W) normalised with normalize_rgbd -> logits (B,21,H,W), bilinearly upsampled to the input.

    Class 0's logit is UNLABELLED_LOGIT (-1e4, not -inf), so softmax gives it probability 0 and argmax never
    predicts it. Runs without gradients; the caller puts the net in eval mode (load_segmenter does).
    """
    check_input(net, rgbd)
    with torch.no_grad():
        return Predictor(net)(rgbd)


def predict_labels(net: nn.Module, rgbd: Tensor) -> Tensor:
    """rgbd (B,4,H,W) -> class ids (B,H,W) in 1..num_classes-1."""
    return predict_logits(net, rgbd)[:, 1:].argmax(dim=1) + 1


__all__ = ["Predictor", "UNLABELLED", "UNLABELLED_LOGIT", "check_input", "predict_labels", "predict_logits"]
