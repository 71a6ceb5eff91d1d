"""Per-frame layouts: 7-Scenes / 3DMatch (frame-NNNNNN.{color,depth,pose}) and Redwood (color/, depth/, .log)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from semmap.data.base import (FrameRecord, RGBDDataset, make_frame, natural_key, pose_is_valid, select_scene_dirs,
                              subsample)
from semmap.errors import DataError
from semmap.formats.trajectory import read_redwood_log
from semmap.types import Intrinsics
from semmap.utils.io import read_matrix, read_rgb, read_uint16_png, require_dir, require_file

FPS = 30.0
SEVEN_SCENES_INVALID = 65535


def _has_frames(folder: Path) -> bool:
    return any(folder.glob("frame-*.depth.png"))


class FramesDataset(RGBDDataset):
    """7-Scenes and 3DMatch: frame-NNNNNN.color.{jpg,png}, .depth.png (mm), .pose.txt; camera-intrinsics.txt."""

    name = "frames"

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, depth_scale: float = 1000.0,
                 intrinsics=None):
        self.root = require_dir(root, "frames root")
        self.depth_scale = float(depth_scale)
        self.cameras: dict[str, np.ndarray] = {}
        skipped: Counter = Counter()
        records = []
        scene_dirs = [self.root] if scenes is None and _has_frames(self.root) else \
            select_scene_dirs(self.root, scenes, _has_frames)
        for scene_dir in scene_dirs:
            self.cameras[scene_dir.name] = self._camera(scene_dir, intrinsics)
            depth_files = sorted(scene_dir.glob("frame-*.depth.png"), key=lambda p: natural_key(p.name))
            if not depth_files:
                raise DataError(scene_dir, "no frame-NNNNNN.depth.png files")
            for depth_path in subsample(depth_files, every_n):
                stem = depth_path.name[: -len(".depth.png")]
                colour = next((scene_dir / f"{stem}.color.{ext}" for ext in ("jpg", "png")
                               if (scene_dir / f"{stem}.color.{ext}").is_file()), None)
                if colour is None:
                    raise DataError(scene_dir / f"{stem}.color.jpg", "colour image not found (.jpg or .png)")
                pose_path = scene_dir / f"{stem}.pose.txt"
                T_wc = read_matrix(pose_path, (4, 4), "pose file") if pose_path.exists() else None
                if T_wc is not None and not pose_is_valid(T_wc):
                    skipped["invalid_pose"] += 1
                    continue
                index = int(stem.split("-")[-1])
                records.append(FrameRecord(scene_dir.name, stem, index / FPS,
                                           {"color": colour, "depth": depth_path}, T_wc))
        super().__init__(records, image_size, skipped)

    def _camera(self, scene_dir: Path, intrinsics) -> np.ndarray:
        if intrinsics is not None:
            fx, fy, cx, cy = intrinsics
            return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        for folder in (scene_dir, scene_dir.parent, self.root):
            if (folder / "camera-intrinsics.txt").is_file():
                return read_matrix(folder / "camera-intrinsics.txt", (3, 3), "camera intrinsics")
        raise DataError(scene_dir / "camera-intrinsics.txt",
                        "camera intrinsics not found here or in the parent folder (or set data.intrinsics)")

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        depth = read_uint16_png(record.files["depth"], "depth image", rgb.shape[:2])
        depth = np.where(depth == SEVEN_SCENES_INVALID, 0, depth).astype(np.float32) / self.depth_scale
        K = Intrinsics.from_matrix(self.cameras[record.scene], rgb.shape[1], rgb.shape[0])
        return make_frame(rgb, depth, K, record, None)


def read_camera_json(path: Path) -> tuple[float, float, float, float]:
    """Open3D's PinholeCameraIntrinsic JSON (intrinsic_matrix column-major) -> fx, fy, cx, cy."""
    try:
        data = json.loads(require_file(path, "camera file").read_text())
        m = np.array(data["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
    except (json.JSONDecodeError, KeyError, ValueError) as error:
        raise DataError(path, f"not an Open3D camera JSON with a 3x3 intrinsic_matrix ({error})") from None
    return m[0, 0], m[1, 1], m[0, 2], m[1, 2]


class RedwoodDataset(RGBDDataset):
    """Redwood: color/NNNNN.jpg, depth/NNNNN.png (mm), trajectory.log (camera-to-world per frame id)."""

    name = "redwood"

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, trajectory: str = "trajectory.log",
                 depth_scale: float = 1000.0, intrinsics=None, camera_file: str | None = None):
        self.root = require_dir(root, "Redwood root")
        self.depth_scale = float(depth_scale)
        if intrinsics is None:
            camera = Path(camera_file) if camera_file else None
            intrinsics = read_camera_json(camera) if camera else (525.0, 525.0, 319.5, 239.5)
        self.camera = tuple(float(v) for v in intrinsics)
        has = lambda d: (d / "color").is_dir() and (d / "depth").is_dir()  # noqa: E731
        scene_dirs = [self.root] if scenes is None and has(self.root) else select_scene_dirs(self.root, scenes, has)
        records = []
        for scene_dir in scene_dirs:
            colour = sorted((p for p in (scene_dir / "color").iterdir() if p.suffix in (".jpg", ".png")),
                            key=lambda p: natural_key(p.name))
            depth = sorted((scene_dir / "depth").glob("*.png"), key=lambda p: natural_key(p.name))
            if not colour or len(colour) != len(depth):
                raise DataError(scene_dir, f"{len(colour)} colour and {len(depth)} depth images: need equal, non-zero")
            log_path = scene_dir / trajectory
            poses = {}
            if log_path.is_file():
                ids, traj = read_redwood_log(log_path)
                poses = {i: traj.T_wc[k].numpy() for k, i in enumerate(ids)}
            for i, (c, d) in subsample(list(enumerate(zip(colour, depth))), every_n):
                if poses and i not in poses:
                    raise DataError(log_path, f"no pose for frame {i}")
                records.append(FrameRecord(scene_dir.name, c.stem, i / FPS, {"color": c, "depth": d}, poses.get(i)))
        super().__init__(records, image_size)

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        depth = read_uint16_png(record.files["depth"], "depth image", rgb.shape[:2]).astype(np.float32)
        fx, fy, cx, cy = self.camera
        K = Intrinsics(fx, fy, cx, cy, rgb.shape[1], rgb.shape[0])
        return make_frame(rgb, depth / self.depth_scale, K, record, None)
