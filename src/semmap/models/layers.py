"""Building blocks shared by the segmenters: conv-BN-ReLU, dilation of a strided backbone, adaptive pooling."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def make_divisible(value: float, divisor: int = 8, minimum: int = 8) -> int:
    """Round a channel count to a multiple of divisor, never below minimum nor 10% under value."""
    rounded = max(minimum, int(value + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * value else rounded


def conv_bn_relu(in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1, groups: int = 1,
                 dilation: int = 1) -> nn.Sequential:
    """Conv (no bias) -> BatchNorm -> ReLU; 'same' padding for odd kernels."""
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride, padding=dilation * (kernel - 1) // 2, dilation=dilation,
                  groups=groups, bias=False),
        nn.BatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    )


def dilate_to_output_stride(module: nn.Module, output_stride: int = 8) -> nn.Module:
    """Remove the strides that would take the output below 1/output_stride and dilate what follows (in place).

    Walks the spatial convolutions in definition order (which is execution order for the backbones here).
    A strided conv whose stride is removed keeps the current rate; every conv after it gets the doubled rate
    (the DeepLab / torchvision `replace_stride_with_dilation` convention).
    """
    stride, rate = 1, 1
    for conv in module.modules():
        if not isinstance(conv, nn.Conv2d) or conv.kernel_size[0] == 1:
            continue
        k = conv.kernel_size[0]
        if conv.stride[0] > 1:
            if stride * conv.stride[0] > output_stride:
                conv.stride = (1, 1)
                conv.dilation, conv.padding = (rate, rate), (rate * (k - 1) // 2,) * 2
                rate *= 2
                continue
            stride *= conv.stride[0]
        conv.dilation, conv.padding = (rate, rate), (rate * (k - 1) // 2,) * 2
    return module


def adaptive_pool_matrix(size: Tensor | int, bins: int, like: Tensor) -> Tensor:
    """(bins, size) averaging matrix of adaptive average pooling along one axis (torch's bin edges).

    Bin i covers [floor(i*size/bins), ceil((i+1)*size/bins)). Built from the size at run time, so it traces
    to shape-dependent ONNX ops (no fixed input size is baked in).
    """
    size = torch.as_tensor(size, device=like.device)
    idx = torch.arange(bins, device=like.device)
    start = torch.div(idx * size, bins, rounding_mode="floor")
    end = torch.div((idx + 1) * size + bins - 1, bins, rounding_mode="floor")
    pos = torch.arange(size, device=like.device)
    mask = (pos[None, :] >= start[:, None]) & (pos[None, :] < end[:, None])
    mask = mask.to(like.dtype)
    return mask / mask.sum(dim=1, keepdim=True)


def adaptive_avg_pool2d(x: Tensor, bins: int) -> Tensor:
    """(B,C,H,W) -> (B,C,bins,bins), equal to F.adaptive_avg_pool2d but exportable with dynamic H, W."""
    P_h = adaptive_pool_matrix(x.shape[-2], bins, x)
    P_w = adaptive_pool_matrix(x.shape[-1], bins, x)
    return torch.matmul(torch.matmul(P_h, x), P_w.transpose(0, 1))
