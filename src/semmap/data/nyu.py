"""NYU Depth v2 labelled frames as flat files: <id>.png, depth_gt_<id>.png (/5000), segm_gt_<id>.png (nyu40)."""

from __future__ import annotations


import numpy as np

from semmap.classes import nyu40_to_class_lut
from semmap.data.base import FrameRecord, RGBDDataset, intrinsics_setting, make_frame, natural_key, subsample
from semmap.errors import ConfigError, DataError
from semmap.types import Intrinsics
from semmap.utils.io import read_image_size, read_label_png, read_rgb, read_uint16_png, require_dir

# The NYU toolbox's colour camera.
NYU_CAMERA = (518.857901, 519.469611, 325.582449, 253.736166)
IGNORE = 255


class NYUDataset(RGBDDataset):
    """Labelled NYUv2 frames, labelled in the class set `classes`: scannet20 (the 40 classes mapped to the 20
    through their nyu40 ids) or nyu40 (the NYU ids themselves, 1..40).

    label_offset: stored value + offset = nyu40 id (1 for files holding 0..39; 0 for files holding 1..40).
    """

    name = "nyu"
    has_labels = True

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, depth_scale: float = 5000.0,
                 label_offset: int = 1, intrinsics=None, classes: str = "scannet20"):
        if classes not in ("scannet20", "nyu40"):
            raise ConfigError(f"NYUv2 is labelled in nyu40 (natively) or scannet20 (mapped); classes={classes} is "
                              "neither")
        self.classes = classes
        self.root = require_dir(root, "NYU root")
        self.depth_scale = float(depth_scale)
        self.label_offset = int(label_offset)
        labels = sorted(self.root.rglob("segm_gt_*.png"), key=lambda p: natural_key(str(p)))
        if scenes is not None:
            labels = [p for p in labels if p.parent.name in set(scenes)]
        if not labels:
            raise DataError(self.root, "no segm_gt_<id>.png label files found")
        records = []
        for label in subsample(labels, every_n):
            frame_id = label.stem[len("segm_gt_"):]
            files = {"color": label.parent / f"{frame_id}.png", "depth": label.parent / f"depth_gt_{frame_id}.png",
                     "label": label}
            records.append(FrameRecord(label.parent.name, frame_id, float(len(records)), files, None))
        size = read_image_size(records[0].files["color"], "colour image")
        K = intrinsics_setting(intrinsics if intrinsics is not None else NYU_CAMERA, size,
                               "data.intrinsics" if intrinsics is not None else "the NYU camera (set data.intrinsics)")
        self.camera = (K.fx, K.fy, K.cx, K.cy)
        super().__init__(records, image_size)

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        depth = read_uint16_png(record.files["depth"], "depth image", rgb.shape[:2])
        raw = read_label_png(record.files["label"], rgb.shape[:2])
        nyu40 = np.where(raw == IGNORE, 0, raw + self.label_offset)
        if nyu40.max() > 40:
            raise DataError(record.files["label"], f"label value {raw[raw != IGNORE].max()} is not a nyu40 class")
        label = nyu40 if self.classes == "nyu40" else nyu40_to_class_lut()[nyu40]
        fx, fy, cx, cy = self.camera
        K = Intrinsics(fx, fy, cx, cy, rgb.shape[1], rgb.shape[0])
        return make_frame(rgb, depth.astype(np.float32) / self.depth_scale, K, record, label)


