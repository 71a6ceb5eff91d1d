"""ADE20K scene parsing (the ADEChallengeData2016 layout): RGB images and 150-class annotations, no depth.

root/images/{training,validation}/<name>.jpg and root/annotations/{training,validation}/<name>.png (values 0..150,
0 = other, our unlabelled). The two folders are the dataset's scenes, `training` and `validation`; frames carry
zero depth (RGB models read the first three channels only) and a nominal pinhole camera (focal = image width).
"""

from __future__ import annotations

import numpy as np

from semmap.class_sets import ADE20K
from semmap.data.base import FrameRecord, RGBDDataset, make_frame, natural_key, subsample
from semmap.errors import DataError
from semmap.types import Intrinsics
from semmap.utils.io import read_label_png, read_rgb, require_dir

SPLITS = ("training", "validation")


class ADE20KDataset(RGBDDataset):
    """ADEChallengeData2016 images with their 150-class annotations (class set ade20k)."""

    name = "ade20k"
    classes = "ade20k"
    has_labels = True

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None):
        self.root = require_dir(root, "ADE20K root (the ADEChallengeData2016 folder)")
        records = []
        for split in scenes or SPLITS:
            if split not in SPLITS:
                raise DataError(self.root, f"ADE20K has the scenes {', '.join(SPLITS)}, not {split!r}")
            images = self.root / "images" / split
            if not images.is_dir():
                if scenes is None:
                    continue
                raise DataError(images, "folder not found (ADEChallengeData2016/images/<split>/*.jpg)")
            for image in subsample(sorted(images.glob("*.jpg"), key=lambda p: natural_key(p.name)), every_n):
                label = self.root / "annotations" / split / f"{image.stem}.png"
                if not label.is_file():
                    raise DataError(label, f"annotation of {image.name} not found")
                records.append(FrameRecord(split, image.stem, float(len(records)),
                                           {"color": image, "label": label}, None))
        if not records:
            raise DataError(self.root, "no images under images/training or images/validation")
        super().__init__(records, image_size)

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        label = read_label_png(record.files["label"], rgb.shape[:2])
        if label.max(initial=0) >= ADE20K.num_classes:
            raise DataError(record.files["label"], f"label value {label.max()} is not an ADE20K class (0..150)")
        h, w = rgb.shape[:2]
        K = Intrinsics(float(w), float(w), w / 2.0, h / 2.0, w, h)  # nominal: the images come without a camera
        return make_frame(rgb, np.zeros((h, w), np.float32), K, record, label)


__all__ = ["ADE20KDataset"]
