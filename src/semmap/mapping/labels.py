"""Label sources without a network: the ground truth as one-hot probabilities, corrupted ground truth, files.

A label source is a callable source(frame) -> (probs (C,H,W) float32, labelled (H,W) bool) for a frame on its
prediction grid; pixels that are not `labelled` carry no prediction. The segmenter source (a network, maybe
CRF-refined) lives in semmap.tasks.map_labels, above the models layer.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import ConfigError, DataError
from semmap.mapping.probabilities import ProbabilityError, check_probabilities, one_hot
from semmap.types import RGBDFrame
from semmap.utils.io import read_label_png


def _require_label(frame: RGBDFrame, source: str) -> Tensor:
    if frame.label is None:
        raise ConfigError(f"labels={source} needs ground-truth labels, but frame {frame.scene}/{frame.frame_id} "
                          "has none (use a labelled dataset or labels=segmenter)")
    return frame.label


class GroundTruthLabels:
    """The oracle: the frame's ground-truth labels as one-hot probabilities (unlabelled pixels: no prediction)."""

    name = "gt"

    def __init__(self, num_classes: int = NUM_CLASSES):
        self.num_classes = int(num_classes)

    def __call__(self, frame: RGBDFrame) -> tuple[Tensor, Tensor]:
        label = _require_label(frame, self.name)
        return one_hot(label, self.num_classes).permute(2, 0, 1).contiguous(), label != UNLABELLED


class NoisyGroundTruthLabels:
    """Ground truth corrupted as in the Sem-SLAM noise ablation (its Table 5).

    gaussian: N(0, level^2) added to each class probability of the one-hot labels, clipped at 0, renormalised.
    salt_pepper: a fraction `level` of the pixels gets a class drawn uniformly from 1..C-1 (one-hot).
    The noise of a frame depends only on seed, scene and frame id, so runs are reproducible.
    """

    name = "gt_noisy"
    KINDS = ("gaussian", "salt_pepper")

    def __init__(self, noise: str = "gaussian", level: float = 0.1, seed: int = 0, num_classes: int = NUM_CLASSES):
        if noise not in self.KINDS:
            raise ConfigError(f"labels.noise must be one of {', '.join(self.KINDS)}, got {noise!r}")
        if not 0.0 <= float(level) <= 1.0:
            raise ConfigError(f"labels.level must lie in [0, 1], got {level}")
        self.noise, self.level, self.seed, self.num_classes = noise, float(level), int(seed), int(num_classes)

    def generator(self, frame: RGBDFrame) -> torch.Generator:
        key = zlib.crc32(f"{self.seed}/{frame.scene}/{frame.frame_id}".encode())
        return torch.Generator().manual_seed(key)

    def __call__(self, frame: RGBDFrame) -> tuple[Tensor, Tensor]:
        label = _require_label(frame, self.name)
        labelled = label != UNLABELLED
        gen = self.generator(frame)
        if self.noise == "salt_pepper":
            flip = torch.rand(label.shape, generator=gen) < self.level
            random = torch.randint(1, self.num_classes, label.shape, generator=gen)
            label = torch.where(flip & labelled, random, label)
            return one_hot(label, self.num_classes).permute(2, 0, 1).contiguous(), labelled
        probs = one_hot(label, self.num_classes).permute(2, 0, 1)
        probs = probs + torch.randn(probs.shape, generator=gen) * self.level
        probs[UNLABELLED] = 0.0
        probs = probs.clamp_min(0.0)
        total = probs.sum(dim=0, keepdim=True)
        fallback = one_hot(label, self.num_classes).permute(2, 0, 1)
        return torch.where(total > 0, probs / total.clamp_min(1e-12), fallback).contiguous(), labelled


class FileLabels:
    """Precomputed per-frame predictions: <path>/<scene>/<frame_id>.npy (or <path>/<frame_id>.npy) holding
    probabilities (C,H,W), or .png label images (class ids, 0 = no prediction) at the prediction grid."""

    name = "files"

    def __init__(self, path: str | Path | None, num_classes: int = NUM_CLASSES, atol: float = 1e-3):
        self.root = None if path is None else Path(path)
        self.num_classes, self.atol = int(num_classes), float(atol)

    def check(self) -> None:
        """Refuse an unset or missing folder (called before any map is built)."""
        if self.root is None:
            raise ConfigError("labels=files needs labels.path=DIR (per-frame .npy probabilities or .png labels)")
        if not self.root.is_dir():
            raise DataError(self.root, "labels folder not found")

    def find(self, frame: RGBDFrame) -> Path:
        self.check()
        for folder in (self.root / frame.scene, self.root):
            for ext in (".npy", ".png"):
                candidate = folder / f"{frame.frame_id}{ext}"
                if candidate.is_file():
                    return candidate
        raise DataError(self.root / frame.scene / f"{frame.frame_id}.npy",
                        "no prediction file for this frame (.npy probabilities or .png labels)")

    def __call__(self, frame: RGBDFrame) -> tuple[Tensor, Tensor]:
        path = self.find(frame)
        shape = (frame.height, frame.width)
        if path.suffix == ".png":
            label = torch.from_numpy(read_label_png(path, shape))
            if int(label.max()) >= self.num_classes:
                raise DataError(path, f"label values up to {int(label.max())}, expected class ids 0..{self.num_classes - 1}")
            return one_hot(label, self.num_classes).permute(2, 0, 1).contiguous(), label != UNLABELLED
        try:
            probs = torch.from_numpy(np.load(path, allow_pickle=False)).to(torch.float32)
        except (ValueError, OSError) as error:
            raise DataError(path, f"cannot be read as a .npy array ({error})") from None
        if probs.shape != (self.num_classes, *shape):
            raise DataError(path, f"probabilities have shape {tuple(probs.shape)}, expected "
                                  f"({self.num_classes}, {shape[0]}, {shape[1]}) for this frame's prediction grid")
        try:
            check_probabilities(probs, dim=0, atol=self.atol)
        except ProbabilityError as error:
            raise DataError(path, str(error)) from None
        return probs.contiguous(), torch.ones(shape, dtype=torch.bool)
