"""labels=files: precomputed per-frame predictions, .npy probabilities or .png class ids, at the prediction grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import ConfigError, DataError
from semmap.labels.ground_truth import one_hot_chw
from semmap.types import LabelPrediction, RGBDFrame
from semmap.utils.io import read_label_png
from semmap.utils.probabilities import ProbabilityError, check_probabilities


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

    def __call__(self, frame: RGBDFrame) -> LabelPrediction:
        path = self.find(frame)
        shape = (frame.height, frame.width)
        if path.suffix == ".png":
            label = torch.from_numpy(read_label_png(path, shape))
            if int(label.max()) >= self.num_classes:
                raise DataError(path, f"label values up to {int(label.max())}, "
                                      f"expected class ids 0..{self.num_classes - 1}")
            return LabelPrediction(one_hot_chw(label, self.num_classes), label != UNLABELLED)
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
        return LabelPrediction(probs.contiguous(), torch.ones(shape, dtype=torch.bool))
