"""Per-frame layouts: 7-Scenes / 3DMatch (frame-NNNNNN.{color,depth,pose}) and Redwood (color/, depth/, .log)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from semmap.data.base import (FrameRecord, RGBDDataset, all_poses_lost, check_intrinsics, intrinsics_from_matrix,
                              intrinsics_setting, make_frame, natural_key, read_pose, select_scene_dirs, subsample)
from semmap.errors import DataError
from semmap.formats.trajectory import read_redwood_log
from semmap.types import Intrinsics
from semmap.utils.io import read_image_size, read_json, read_matrix, read_rgb, read_uint16_png, require_dir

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
            depth_files = sorted(scene_dir.glob("frame-*.depth.png"), key=lambda p: natural_key(p.name))
            if not depth_files:
                raise DataError(scene_dir, "no frame-NNNNNN.depth.png files")
            scene_records, lost = [], []
            for depth_path in subsample(depth_files, every_n):
                stem = depth_path.name[: -len(".depth.png")]
                colour = next((scene_dir / f"{stem}.color.{ext}" for ext in ("jpg", "png")
                               if (scene_dir / f"{stem}.color.{ext}").is_file()), None)
                if colour is None:
                    raise DataError(scene_dir / f"{stem}.color.jpg", "colour image not found (.jpg or .png)")
                pose_path = scene_dir / f"{stem}.pose.txt"
                T_wc = None
                if pose_path.exists():
                    T_wc = read_pose(pose_path)  # None: marked lost (-inf); not rigid: an error naming the file
                    if T_wc is None:
                        skipped["invalid_pose"] += 1
                        lost.append(pose_path.name)
                        continue
                index = int(stem.split("-")[-1])
                scene_records.append(FrameRecord(scene_dir.name, stem, index / FPS,
                                                 {"color": colour, "depth": depth_path}, T_wc))
            if not scene_records:
                raise all_poses_lost(scene_dir, lost)
            self.cameras[scene_dir.name] = self._camera(scene_dir, intrinsics, scene_records[0])
            records += scene_records
        super().__init__(records, image_size, skipped)

    def _camera(self, scene_dir: Path, intrinsics, first: FrameRecord) -> np.ndarray:
        """The scene's camera matrix (3,3), checked against the size of its first colour image."""
        size = read_image_size(first.files["color"], "colour image")
        if intrinsics is not None:
            return intrinsics_setting(intrinsics, size).K.numpy()
        for folder in (scene_dir, scene_dir.parent, self.root):
            path = folder / "camera-intrinsics.txt"
            if path.is_file():
                M = read_matrix(path, (3, 3), "camera intrinsics")
                intrinsics_from_matrix(M, size, path)
                return M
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
    data = read_json(path, "camera file")
    try:
        m = np.array(data["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise DataError(path, f"not an Open3D camera JSON with a 3x3 intrinsic_matrix ({error})") from None
    return m[0, 0], m[1, 1], m[0, 2], m[1, 2]


class RedwoodDataset(RGBDDataset):
    """Redwood: color/NNNNN.jpg, depth/NNNNN.png (mm), trajectory.log (camera-to-world per frame id)."""

    name = "redwood"

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, trajectory: str = "trajectory.log",
                 depth_scale: float = 1000.0, intrinsics=None, camera_file: str | None = None):
        self.root = require_dir(root, "Redwood root")
        self.depth_scale = float(depth_scale)
        source = "data.intrinsics"
        if intrinsics is None:
            camera = Path(camera_file) if camera_file else None
            intrinsics = read_camera_json(camera) if camera else (525.0, 525.0, 319.5, 239.5)
            source = camera or "the default Redwood camera"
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
        size = read_image_size(records[0].files["color"], "colour image")
        if isinstance(source, Path):
            K = check_intrinsics(Intrinsics(*(float(v) for v in intrinsics), size[1], size[0]), source)
        else:
            K = intrinsics_setting(intrinsics, size, source)
        self.camera = (K.fx, K.fy, K.cx, K.cy)
        super().__init__(records, image_size)

    def load_native(self, record: FrameRecord):
        rgb = read_rgb(record.files["color"])
        depth = read_uint16_png(record.files["depth"], "depth image", rgb.shape[:2]).astype(np.float32)
        fx, fy, cx, cy = self.camera
        K = Intrinsics(fx, fy, cx, cy, rgb.shape[1], rgb.shape[0])
        return make_frame(rgb, depth / self.depth_scale, K, record, None)
