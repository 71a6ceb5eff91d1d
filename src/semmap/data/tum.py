"""TUM RGB-D sequences: rgb.txt, depth.txt, groundtruth.txt; depth PNG / 5000; no labels.

A frame carries its colour image's timestamp (also its frame id), as ORB-SLAM2 and the benchmark's tools do, so a
trajectory they write associates to the frames directly; the ground-truth pose is the one nearest to it.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from semmap.data.base import FrameRecord, RGBDDataset, intrinsics_setting, make_frame, select_scene_dirs, subsample
from semmap.errors import DataError
from semmap.formats.timestamps import associate, read_stamped_lines
from semmap.formats.trajectory import read_tum
from semmap.types import Intrinsics
from semmap.utils.io import read_image_size, read_rgb, read_uint16_png, require_dir

# The benchmark's published colour intrinsics per camera; the ROS default for anything else.
TUM_CAMERAS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
    "default": (525.0, 525.0, 319.5, 239.5),
}


def camera_for(sequence: str) -> tuple[float, float, float, float]:
    for key, value in TUM_CAMERAS.items():
        if key in sequence:
            return value
    return TUM_CAMERAS["default"]


class TUMDataset(RGBDDataset):
    """TUM RGB-D: colour and depth associated by nearest timestamp, ground truth where it exists."""

    name = "tum"

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, max_dt: float = 0.02,
                 max_dt_groundtruth: float = 0.02, depth_scale: float = 5000.0, intrinsics=None,
                 require_pose: bool = True):
        self.root = require_dir(root, "TUM root")
        self.depth_scale = float(depth_scale)
        self.cameras: dict[str, tuple[float, float, float, float]] = {}
        skipped: Counter = Counter()
        records = []
        has_lists = lambda d: (d / "rgb.txt").is_file() and (d / "depth.txt").is_file()  # noqa: E731
        scene_dirs = [self.root] if scenes is None and has_lists(self.root) else \
            select_scene_dirs(self.root, scenes, has_lists)
        for scene_dir in scene_dirs:
            scene_records = self._scene_records(scene_dir, every_n, max_dt, max_dt_groundtruth, require_pose, skipped)
            if scene_records:
                size = read_image_size(scene_records[0].files["color"], "colour image")
                cam = intrinsics_setting(intrinsics if intrinsics is not None else camera_for(scene_dir.name), size,
                                         "data.intrinsics" if intrinsics is not None else
                                         f"the TUM camera of {scene_dir.name} (set data.intrinsics)")
                self.cameras[scene_dir.name] = (cam.fx, cam.fy, cam.cx, cam.cy)
            records += scene_records
        if not records:
            raise DataError(self.root, "no frames with colour, depth (and a pose) could be associated")
        super().__init__(records, image_size, skipped)

    def _scene_records(self, scene_dir: Path, every_n, max_dt, max_dt_gt, require_pose, skipped) -> list:
        rgb = read_stamped_lines(scene_dir / "rgb.txt")
        depth = read_stamped_lines(scene_dir / "depth.txt")
        pairs = associate(np.array([t for t, _ in depth]), np.array([t for t, _ in rgb]), max_dt)
        skipped["no_matching_rgb"] += len(depth) - len(pairs)
        gt_path = scene_dir / "groundtruth.txt"
        gt = read_tum(gt_path) if gt_path.is_file() else None
        pose_of = {}
        if gt is not None:
            stamps = np.array([rgb[j][0] for _, j in pairs])  # the frame's time is its colour image's
            pose_of = dict(associate(stamps, gt.timestamps.numpy(), max_dt_gt))
        records = []
        for k, (i_depth, i_rgb) in enumerate(pairs):
            T_wc = None
            if gt is not None:
                if k not in pose_of:
                    if require_pose:
                        skipped["no_groundtruth_pose"] += 1
                        continue
                else:
                    T_wc = gt.T_wc[pose_of[k]].numpy()
            stamp = rgb[i_rgb][0]  # as ORB-SLAM2 and the TUM tools stamp an RGB-D frame
            files = {"color": scene_dir / rgb[i_rgb][1][0], "depth": scene_dir / depth[i_depth][1][0]}
            records.append(FrameRecord(scene_dir.name, f"{stamp:.6f}", stamp, files, T_wc))
        return subsample(records, every_n)

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        depth = read_uint16_png(record.files["depth"], "depth image", rgb.shape[:2])
        fx, fy, cx, cy = self.cameras[record.scene]
        K = Intrinsics(fx, fy, cx, cy, rgb.shape[1], rgb.shape[0])
        return make_frame(rgb, depth.astype(np.float32) / self.depth_scale, K, record, None)



