"""Checks on what a dense CRF is given: iterations, kernel parameters, probabilities, the colour image."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from semmap.errors import ConfigError, SemmapError

MAX_ITERATIONS = 5
SUM_TOLERANCE = 1e-3  # how far a pixel's probabilities may sum from 1


def check_iterations(iterations) -> int:
    """crf.iterations must be a whole number in 0..5."""
    number = _number(iterations)
    if isinstance(iterations, bool) or not number.is_integer() or not 0 <= number <= MAX_ITERATIONS:
        raise ConfigError(f"crf.iterations must be a whole number in 0..{MAX_ITERATIONS}, got {iterations}")
    return int(number)


def _number(value) -> float:
    """float(value), NaN where it is no number (null, text): the checks then refuse it with its key."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def check_positive(name: str, value) -> float:
    number = _number(value)
    if isinstance(value, bool) or not math.isfinite(number) or number <= 0:
        raise ConfigError(f"crf.{name} must be a positive number, got {value}")
    return number


def check_weight(name: str, value) -> float:
    number = _number(value)
    if isinstance(value, bool) or not math.isfinite(number) or number < 0:
        raise ConfigError(f"crf.{name} (a Potts compatibility weight) must be a number >= 0, got {value}")
    return number


class CRFParameters:
    """The iterations and kernel parameters every dense CRF backend takes, checked (crf.* config keys)."""

    NAMES = ("iterations", "gaussian_sxy", "gaussian_compat", "bilateral_sxy", "bilateral_srgb", "bilateral_compat")

    def __init__(self, iterations: int = 5, gaussian_sxy: float = 3.0, gaussian_compat: float = 3.0,
                 bilateral_sxy: float = 80.0, bilateral_srgb: float = 13.0, bilateral_compat: float = 10.0):
        self.iterations = check_iterations(iterations)
        self.gaussian_sxy = check_positive("gaussian_sxy", gaussian_sxy)
        self.gaussian_compat = check_weight("gaussian_compat", gaussian_compat)
        self.bilateral_sxy = check_positive("bilateral_sxy", bilateral_sxy)
        self.bilateral_srgb = check_positive("bilateral_srgb", bilateral_srgb)
        self.bilateral_compat = check_weight("bilateral_compat", bilateral_compat)

    def _repr_fields(self) -> list[str]:
        return [f"{name}={getattr(self, name)}" for name in self.NAMES]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self._repr_fields())})"


def check_inputs(probs, rgb) -> tuple[Tensor, Tensor]:
    """A CRF's checked inputs: probabilities (C,H,W) float32 and the colour image (H,W,3) uint8 of the same size."""
    probs = check_probs(probs)
    return probs, check_rgb(rgb, tuple(probs.shape[1:]))


def check_probs(probs) -> Tensor:
    """Class probabilities (C,H,W), each pixel summing to one -> float32 tensor; SemmapError otherwise."""
    probs = torch.as_tensor(probs)
    if probs.ndim != 3 or probs.shape[0] < 2:
        raise SemmapError(f"CRF input must be class probabilities (C,H,W) with C >= 2, got shape {tuple(probs.shape)}")
    if not probs.is_floating_point():
        raise SemmapError(f"CRF input must be floating-point probabilities, got {probs.dtype}")
    probs = probs.to(torch.float32)
    total = probs.sum(0)  # NaN or inf anywhere shows in its pixel's sum: one pass for both checks
    error = (total - 1).abs_()
    worst = float(error.max())
    if not worst <= SUM_TOLERANCE:  # also True for NaN
        finite = torch.isfinite(total)
        if not bool(finite.all()):
            y, x = (~finite).nonzero()[0].tolist()
            raise SemmapError(f"CRF input holds NaN or infinite values (first at pixel y={y}, x={x}); "
                              "the network's logits are not finite")
        lo, hi = (float(v) for v in torch.aminmax(probs))
        if lo < -SUM_TOLERANCE or hi > 1 + SUM_TOLERANCE:
            raise SemmapError(f"CRF input is not probabilities: values range {lo:.4g}..{hi:.4g}, outside [0,1] "
                              "(pass softmax(logits), not logits)")
        y, x = divmod(int(error.argmax()), probs.shape[2])
        raise SemmapError(f"CRF input probabilities do not sum to one over the classes (off by {worst:.4g} at "
                          f"pixel y={y}, x={x}); pass softmax(logits) over the class axis")
    lo = float(probs.min())
    if lo < -SUM_TOLERANCE:  # sums of one can still hide negative values
        raise SemmapError(f"CRF input is not probabilities: it holds negative values (down to {lo:.4g})")
    return probs


def check_rgb(rgb, size: tuple[int, int]) -> Tensor:
    """The colour image (H,W,3) uint8 (numpy or tensor) of the same H,W as the probabilities -> uint8 tensor."""
    if isinstance(rgb, np.ndarray):
        rgb = torch.from_numpy(np.ascontiguousarray(rgb))
    if not isinstance(rgb, Tensor):
        raise SemmapError(f"CRF image must be an (H,W,3) uint8 array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise SemmapError(f"CRF image must be (H,W,3) uint8 RGB, got shape {tuple(rgb.shape)}")
    if rgb.dtype != torch.uint8:
        raise SemmapError(f"CRF image must be uint8 (0..255), got {rgb.dtype}; convert with (rgb*255).round()")
    if tuple(rgb.shape[:2]) != tuple(size):
        raise SemmapError(f"CRF image is {rgb.shape[1]}x{rgb.shape[0]} but the probabilities are "
                          f"{size[1]}x{size[0]}; upsample the logits to the frame first")
    return rgb
