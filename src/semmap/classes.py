"""ScanNet's 20 benchmark classes: ids 1..20, 0 = unlabelled. The one place names and colours live."""

from __future__ import annotations

import numpy as np
import torch

NUM_CLASSES = 21  # 20 benchmark classes + unlabelled (0)
UNLABELLED = 0

# (name, nyu40 id, colour) in benchmark order; class id = position + 1.
_TABLE = [
    ("wall", 1, (174, 199, 232)),
    ("floor", 2, (152, 223, 138)),
    ("cabinet", 3, (31, 119, 180)),
    ("bed", 4, (255, 187, 120)),
    ("chair", 5, (188, 189, 34)),
    ("sofa", 6, (140, 86, 75)),
    ("table", 7, (255, 152, 150)),
    ("door", 8, (214, 39, 40)),
    ("window", 9, (197, 176, 213)),
    ("bookshelf", 10, (148, 103, 189)),
    ("picture", 11, (196, 156, 148)),
    ("counter", 12, (23, 190, 207)),
    ("desk", 14, (247, 182, 210)),
    ("curtain", 16, (219, 219, 141)),
    ("refrigerator", 24, (255, 127, 14)),
    ("shower curtain", 28, (158, 218, 229)),
    ("toilet", 33, (44, 160, 44)),
    ("sink", 34, (112, 128, 144)),
    ("bathtub", 36, (227, 119, 194)),
    ("otherfurniture", 39, (82, 84, 163)),
]

CLASS_NAMES: tuple[str, ...] = ("unlabelled",) + tuple(name for name, _, _ in _TABLE)
NYU40_IDS: tuple[int, ...] = tuple(nyu for _, nyu, _ in _TABLE)
PALETTE = np.array([(0, 0, 0)] + [colour for _, _, colour in _TABLE], dtype=np.uint8)  # (21, 3)
CLASS_ID = {name: i for i, name in enumerate(CLASS_NAMES)}


def nyu40_to_class_lut(size: int = 256) -> np.ndarray:
    """Lookup table (size,) int64 from nyu40 id to class id 0..20 (anything unlisted -> 0)."""
    lut = np.zeros(size, dtype=np.int64)
    for class_id, nyu in enumerate(NYU40_IDS, start=1):
        lut[nyu] = class_id
    return lut


def colorize(label: np.ndarray | torch.Tensor, palette: np.ndarray = PALETTE) -> np.ndarray:
    """Class ids (H,W) -> uint8 colour image (H,W,3) in the class colours (palette (K,3): another class set's);
    ids outside 0..K-1 are an error."""
    label = label.cpu().numpy() if isinstance(label, torch.Tensor) else np.asarray(label)
    if label.size and (label.min() < 0 or label.max() >= len(palette)):
        raise ValueError(f"class ids must be in 0..{len(palette) - 1}, got {label.min()}..{label.max()}")
    return palette[label]
