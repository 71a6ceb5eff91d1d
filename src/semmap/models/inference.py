"""Full-resolution logits from a segmenter: bilinear upsampling of the 1/8 output, class 0 never predicted."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semmap.classes import UNLABELLED
from semmap.errors import ConfigError
from semmap.models.heads import ClassifierHead
from semmap.utils.probabilities import predicted_labels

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
    return predicted_labels(predict_logits(net, rgbd), dim=1)


def final_classifier(net: nn.Module) -> ClassifierHead:
    """The net's last ClassifierHead (in net.head): its input is the penultimate layer."""
    head = getattr(net, "head", None)
    found = [m for m in head.modules() if isinstance(m, ClassifierHead)] if isinstance(head, nn.Module) else []
    if not found:
        raise ConfigError(f"the segmenter ({type(net).__name__}) has no ClassifierHead in its head, so no "
                          "penultimate-layer features to return")
    return found[-1]


def feature_channels(net: nn.Module) -> int:
    """F of predict_logits_and_features: mobilenet_rgbd make_divisible(1024 w), the PSPNets head_channels."""
    return int(final_classifier(net).classifier.in_channels)


def predict_logits_and_features(net: nn.Module, rgbd: Tensor) -> tuple[Tensor, Tensor]:
    """rgbd (B,4,H,W) normalised -> logits (B,num_classes,H,W) exactly as predict_logits, features (B,F,H,W) float32.

    features: the input of the final 1x1 classifier at 1/8 resolution (mobilenet_rgbd: the backbone's output;
    the PSPNets: the 3x3 conv after pyramid pooling), upsampled bilinearly (align_corners=False) to the input
    size like the logits. F = feature_channels(net). Runs without gradients.
    """
    check_input(net, rgbd)
    captured = []
    hook = final_classifier(net).register_forward_pre_hook(lambda module, args: captured.append(args[0]))
    try:
        with torch.no_grad():
            logits = Predictor(net)(rgbd)
    finally:
        hook.remove()
    features = F.interpolate(captured[-1].float(), size=rgbd.shape[-2:], mode="bilinear", align_corners=False)
    return logits, features


__all__ = ["Predictor", "UNLABELLED", "UNLABELLED_LOGIT", "check_input", "feature_channels", "final_classifier",
           "predict_labels", "predict_logits", "predict_logits_and_features"]
