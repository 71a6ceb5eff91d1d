"""ORB keypoints with an adaptive FAST threshold, and the depth at each keypoint."""

from __future__ import annotations

from dataclasses import dataclass

import math

import cv2
import numpy as np
import torch

from semmap.errors import ConfigError

EXTRACTOR_KEY = "poses.source.extractor"  # where poses=orb configures the extractor


@dataclass
class FrameFeatures:
    """Keypoints of one frame: uv (N,2) float32 pixels, octave (N,) int, descriptors (N,32) uint8,
    depth (N,) float32 metres (0 = no reliable depth), the FAST threshold that produced them."""

    uv: np.ndarray
    octave: np.ndarray
    descriptors: np.ndarray
    depth: np.ndarray
    fast_threshold: int

    def __len__(self) -> int:
        return int(self.uv.shape[0])


def to_gray(rgb: torch.Tensor) -> np.ndarray:
    """rgb (3,H,W) float in [0,1] -> (H,W) uint8 grey."""
    a = rgb.detach().cpu().numpy().astype(np.float32, copy=False)
    gray = a[0] * np.float32(0.299 * 255)
    gray += a[1] * np.float32(0.587 * 255)
    gray += a[2] * np.float32(0.114 * 255)
    gray += np.float32(0.5)
    return np.clip(gray, 0, 255, out=gray).astype(np.uint8)


def setting(key: str, value, ok, needs: str) -> float:
    """A finite number from the config for which ok(value) holds, or a ConfigError naming the key and value."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number) or not ok(number):
        raise ConfigError(f"{key} must be {needs}, got {value!r}")
    return number


class OrbExtractor:
    """cv2 ORB with an adaptive FAST threshold.

    The threshold follows the texture: it starts at `fast_threshold`; a frame that gives fewer than
    `min_fraction * n_features` keypoints is detected again with lower thresholds down to `min_fast_threshold`
    (weak texture), and the threshold carried to the next frame rises again when a frame has plenty.
    """

    def __init__(self, n_features: int = 1000, scale_factor: float = 1.2, n_levels: int = 8,
                 fast_threshold: int = 20, min_fast_threshold: int = 5, min_fraction: float = 0.6,
                 edge_threshold: int = 19):
        n_features = setting("poses.n_features", n_features, lambda v: v >= 50 and v.is_integer(),
                             "a whole number >= 50")
        scale_factor = setting(f"{EXTRACTOR_KEY}.scale_factor", scale_factor, lambda v: 1.0 < v < 2.0, "in (1, 2)")
        n_levels = setting(f"{EXTRACTOR_KEY}.n_levels", n_levels, lambda v: v >= 1 and v.is_integer(),
                           "a whole number >= 1")
        fast_threshold = setting(f"{EXTRACTOR_KEY}.fast_threshold", fast_threshold,
                                 lambda v: 1 <= v <= 255 and v.is_integer(), "a whole number in 1..255")
        min_fast_threshold = setting(f"{EXTRACTOR_KEY}.min_fast_threshold", min_fast_threshold,
                                     lambda v: 1 <= v <= fast_threshold and v.is_integer(),
                                     f"a whole number in 1..fast_threshold ({fast_threshold:g})")
        min_fraction = setting(f"{EXTRACTOR_KEY}.min_fraction", min_fraction, lambda v: 0 < v <= 1, "in (0, 1]")
        edge_threshold = int(setting(f"{EXTRACTOR_KEY}.edge_threshold", edge_threshold,
                                     lambda v: v >= 0 and v.is_integer(), "a whole number >= 0"))
        self.n_features, self.scale_factor, self.n_levels = int(n_features), float(scale_factor), int(n_levels)
        self.max_threshold, self.min_threshold = int(fast_threshold), int(min_fast_threshold)
        self.min_fraction = float(min_fraction)
        self.threshold = self.max_threshold
        self.orb = cv2.ORB_create(nfeatures=self.n_features, scaleFactor=self.scale_factor, nlevels=self.n_levels,
                                  edgeThreshold=edge_threshold, patchSize=31, fastThreshold=self.threshold)
        self.sigma = self.scale_factor ** np.arange(self.n_levels)  # pixel noise per octave

    def reset(self) -> None:
        self.threshold = self.max_threshold

    def detect(self, gray: np.ndarray) -> tuple[list, np.ndarray | None, int]:
        """(keypoints, descriptors, threshold used) for a (H,W) uint8 image."""
        threshold = self.threshold
        while True:
            self.orb.setFastThreshold(threshold)
            keypoints, descriptors = self.orb.detectAndCompute(gray, None)
            enough = len(keypoints) >= self.min_fraction * self.n_features
            if enough or threshold <= self.min_threshold:
                break
            threshold = max(self.min_threshold, threshold // 2)
        # carry the threshold: lower after a weak frame, back up towards the start after a rich one
        self.threshold = threshold if not enough or threshold == self.max_threshold else \
            min(self.max_threshold, threshold + 2)
        return keypoints, descriptors, threshold

    def __call__(self, gray: np.ndarray, depth: np.ndarray, min_depth: float, max_depth: float,
                 max_depth_step: float = 0.05) -> FrameFeatures:
        keypoints, descriptors, threshold = self.detect(gray)
        if not keypoints:
            return FrameFeatures(np.zeros((0, 2), np.float32), np.zeros(0, np.int64), np.zeros((0, 32), np.uint8),
                                 np.zeros(0, np.float32), threshold)
        uv = np.array([k.pt for k in keypoints], dtype=np.float32)
        octave = np.array([k.octave for k in keypoints], dtype=np.int64)
        return FrameFeatures(uv, octave, descriptors, keypoint_depth(depth, uv, min_depth, max_depth, max_depth_step),
                             threshold)


def keypoint_depth(depth: np.ndarray, uv: np.ndarray, min_depth: float, max_depth: float,
                   max_step: float = 0.05) -> np.ndarray:
    """Depth (H,W) metres at keypoints uv (N,2) -> (N,), 0 where missing, out of range or on a depth edge.

    A depth edge: the 3x3 neighbourhood spans more than `max_step` times the depth (or has a hole).
    """
    h, w = depth.shape
    u = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    d = depth[v, u].astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    lo = cv2.erode(depth, kernel)[v, u]
    hi = cv2.dilate(depth, kernel)[v, u]
    ok = (d > min_depth) & (d < max_depth) & (lo > 0) & (hi - lo <= max_step * d)
    return np.where(ok, d, 0.0).astype(np.float32)
