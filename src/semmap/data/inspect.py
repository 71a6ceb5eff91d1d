"""Summary statistics of a dataset: usable frames, skips, depth range, class pixel counts."""

from __future__ import annotations

from collections import Counter

import numpy as np
import torch
from tqdm.auto import tqdm

from semmap.classes import CLASS_NAMES
from semmap.data.base import RGBDDataset

DEPTH_BIN_M = 0.001  # median of depth from a 1 mm histogram
DEPTH_BINS = 100_000  # up to 100 m


def summarize(dataset: RGBDDataset, progress: bool | None = None, names=CLASS_NAMES) -> dict:
    """Read every frame once; returns the report fields of `task=inspect`, pixels per class by `names` (the data's
    class set). progress None: a bar on a terminal."""
    class_pixels = torch.zeros(len(names), dtype=torch.int64)
    depth_hist = torch.zeros(DEPTH_BINS, dtype=torch.int64)
    depth_min, depth_max = float("inf"), 0.0
    sizes: Counter = Counter()
    per_scene: Counter = Counter()
    labelled = outside = 0
    for frame in tqdm(dataset, total=len(dataset), desc=f"inspecting {dataset.name}",
                      disable=None if progress is None else not progress):
        sizes[(frame.height, frame.width)] += 1
        per_scene[frame.scene] += 1
        valid = frame.depth[frame.depth > 0]
        if valid.numel():
            depth_min, depth_max = min(depth_min, float(valid.min())), max(depth_max, float(valid.max()))
            bins = (valid / DEPTH_BIN_M).long().clamp(0, DEPTH_BINS - 1)
            depth_hist += torch.bincount(bins, minlength=DEPTH_BINS)
        if frame.label is not None:
            labelled += 1
            counts = torch.bincount(frame.label.reshape(-1), minlength=len(names))
            class_pixels += counts[:len(names)]
            outside += int(counts[len(names):].sum())  # ids the class set does not have
    total = int(depth_hist.sum())
    median = None
    if total:
        k = int(torch.searchsorted(depth_hist.cumsum(0), torch.tensor((total + 1) // 2)))
        median = (k + 0.5) * DEPTH_BIN_M
    (height, width), _ = sizes.most_common(1)[0] if sizes else ((0, 0), 0)
    report = {
        "dataset": dataset.name,
        "scenes": len(per_scene),
        "scene_names": sorted(per_scene),
        "frames": len(dataset),
        "frames_per_scene": dict(sorted(per_scene.items())),
        "skipped": dict(dataset.skipped),
        "image_size": [height, width],
        "depth_m": {"min": depth_min if total else None, "median": median, "max": depth_max if total else None,
                    "valid_fraction": total / max(1, sum(h * w * n for (h, w), n in sizes.items()))},
        "labelled_frames": labelled,
        "class_pixels": {names[i]: int(class_pixels[i]) for i in range(len(names))},
        "pixels_outside_class_set": outside,
    }
    if len(sizes) > 1:
        report["image_sizes"] = {f"{h}x{w}": n for (h, w), n in sizes.items()}
    return report


def sample_indices(n: int, k: int) -> list[int]:
    """k indices spread evenly over range(n)."""
    if n == 0:
        return []
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, min(k, n))})
