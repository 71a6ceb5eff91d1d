"""Replica renders: the NICE-SLAM export (results/frame*.jpg, depth*.png, traj.txt) and Semantic-NeRF's layout."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from semmap.data.base import (FrameRecord, RGBDDataset, all_poses_lost, check_class_ids, check_intrinsics, check_pose,
                              make_frame, natural_key, select_scene_dirs, subsample)
from semmap.errors import ConfigError, DataError
from semmap.formats.trajectory import read_matrix_rows
from semmap.types import Intrinsics
from semmap.utils.io import read_json, read_label_png, read_rgb, read_text, read_uint16_png, require_dir

# NICE-SLAM's Replica camera (its configs/Replica/replica.yaml); overridden by a cam_params.json beside the scenes.
NICE_SLAM_CAMERA = {"w": 1200, "h": 680, "fx": 600.0, "fy": 600.0, "cx": 599.5, "cy": 339.5, "scale": 6553.5}
RENDER_FPS = 30.0


def read_camera_json(path: Path) -> dict:
    camera = read_json(path, "camera file")
    if isinstance(camera, dict):
        camera = camera.get("camera", camera)  # nvblox nests the values under "camera"
    if not isinstance(camera, dict):
        raise DataError(path, "camera file must hold an object with w, h, fx, fy, cx, cy")
    missing = [k for k in ("w", "h", "fx", "fy", "cx", "cy") if k not in camera]
    if missing:
        raise DataError(path, f"camera file lacks {missing}")
    return camera


def camera_intrinsics(cam: dict, source: Path | str) -> tuple[Intrinsics, float]:
    """A camera dict {w, h, fx, fy, cx, cy, scale} from `source` (a cam_params.json or data.camera) ->
    (Intrinsics, depth scale), refusing values that are not numbers or no possible camera."""
    def refuse(problem: str):
        return DataError(source, problem) if isinstance(source, Path) else ConfigError(f"{source}: {problem}")

    try:
        fx, fy, cx, cy, w, h, scale = (float(cam[k]) for k in ("fx", "fy", "cx", "cy", "w", "h", "scale"))
    except (TypeError, ValueError) as error:
        raise refuse(f"camera values must be numbers ({error})") from None
    if not (np.isfinite(scale) and scale > 0):
        raise refuse(f"depth scale {scale:g} must be a number > 0 (depth units per metre)")
    if not (w.is_integer() and h.is_integer()):
        raise refuse(f"image size w={w:g}, h={h:g} must be whole numbers")
    return check_intrinsics(Intrinsics(fx, fy, cx, cy, int(w), int(h)), source), scale


class ReplicaDataset(RGBDDataset):
    """Replica sequences as NICE-SLAM or Semantic-NeRF export them; labels where present."""

    name = "replica"

    def __init__(self, root, scenes=None, every_n: int = 1, image_size=None, camera: dict | None = None,
                 label_map: str | Path | None = None, classes: str = "scannet20", num_classes: int = 21):
        self.root = require_dir(root, "Replica root")
        # the label map's class ids are of the class set the run names (classes=...): checked against its size
        self.classes, self.num_classes = str(classes), int(num_classes)
        self.label_lut = None if label_map is None else read_label_csv(Path(label_map))
        skipped: Counter = Counter()
        records = []
        self.cameras: dict[str, Intrinsics] = {}
        self.depth_scale: dict[str, float] = {}
        for scene_dir in select_scene_dirs(self.root, scenes, _layout_of):
            layout = _layout_of(scene_dir)
            if layout is None:
                raise DataError(scene_dir, "neither a NICE-SLAM (results/, traj.txt) nor a Semantic-NeRF "
                                           "(rgb/, depth/, traj_w_c.txt) Replica layout")
            cam = dict(NICE_SLAM_CAMERA if layout == "nice_slam" else {**NICE_SLAM_CAMERA, "scale": 1000.0})
            source = "NICE-SLAM's Replica camera (set data.camera)"
            for place in (scene_dir / "cam_params.json", self.root / "cam_params.json"):
                if place.is_file():
                    cam.update(read_camera_json(place))
                    source = place
                    break
            if camera:
                cam.update(dict(camera))
                source = "data.camera"
            self.cameras[scene_dir.name], self.depth_scale[scene_dir.name] = camera_intrinsics(cam, source)
            records += _scene_records(scene_dir, layout, every_n, skipped)
        self.has_labels = any("label" in r.files for r in records)
        super().__init__(records, image_size, skipped)

    def load_native(self, record: FrameRecord):
        K = self.cameras[record.scene]
        rgb = read_rgb(record.files["color"])
        if rgb.shape[:2] != (K.height, K.width):
            raise DataError(record.files["color"], f"colour image is {rgb.shape[1]}x{rgb.shape[0]}, the camera "
                                                   f"is {K.width}x{K.height}")
        depth = read_uint16_png(record.files["depth"], "depth image", (K.height, K.width))
        label = None
        if "label" in record.files:
            label = read_label_png(record.files["label"], (K.height, K.width))
            if self.label_lut is not None:
                label = np.where(label < len(self.label_lut), self.label_lut[np.minimum(label, len(self.label_lut) - 1)], 0)
            label = check_class_ids(label, record.files["label"], self.num_classes)
        return make_frame(rgb, depth.astype(np.float32) / self.depth_scale[record.scene], K, record, label)


def read_label_csv(path: Path) -> np.ndarray:
    """'raw_id,class_id' lines -> lookup table; raw ids not listed map to 0 (unlabelled)."""
    pairs = []
    for line_no, line in enumerate(read_text(path, "label map").splitlines(), start=1):
        line = line.split("#")[0].strip()
        if not line or line.lower().startswith("raw"):
            continue
        try:
            raw, cls = (int(v) for v in line.replace(",", " ").split())
        except ValueError:
            raise DataError(path, f"line {line_no}: expected 'raw_id,class_id'") from None
        pairs.append((raw, cls))
    if not pairs:
        raise DataError(path, "label map is empty")
    lut = np.zeros(max(r for r, _ in pairs) + 1, dtype=np.int64)
    for raw, cls in pairs:
        lut[raw] = cls
    return lut


def _layout_of(scene_dir: Path) -> str | None:
    if (scene_dir / "results").is_dir() and (scene_dir / "traj.txt").is_file():
        return "nice_slam"
    if (scene_dir / "rgb").is_dir() and (scene_dir / "traj_w_c.txt").is_file():
        return "semantic_nerf"
    return None


def _scene_records(scene_dir: Path, layout: str, every_n: int, skipped: Counter) -> list[FrameRecord]:
    if layout == "nice_slam":
        traj = scene_dir / "traj.txt"
        colour = sorted((scene_dir / "results").glob("frame*.jpg"), key=lambda p: natural_key(p.name))
        colour += sorted((scene_dir / "results").glob("frame*.png"), key=lambda p: natural_key(p.name))
        index_of = lambda p: int(p.stem[len("frame"):])  # noqa: E731
        depth_of = lambda i: scene_dir / "results" / f"depth{i:06d}.png"  # noqa: E731
        label_of = lambda i: scene_dir / "results" / f"semantic{i:06d}.png"  # noqa: E731
    else:
        traj = scene_dir / "traj_w_c.txt"
        colour = sorted((scene_dir / "rgb").glob("rgb_*.png"), key=lambda p: natural_key(p.name))
        index_of = lambda p: int(p.stem[len("rgb_"):])  # noqa: E731
        depth_of = lambda i: scene_dir / "depth" / f"depth_{i}.png"  # noqa: E731
        label_of = lambda i: scene_dir / "semantic_class" / f"semantic_class_{i}.png"  # noqa: E731
    if not colour:
        raise DataError(scene_dir, "no colour frames found")
    poses = read_matrix_rows(traj, finite=False).T_wc.numpy()  # refuses poses that are not rigid, naming the line
    records, lost = [], []
    for path in subsample(colour, every_n):
        i = index_of(path)
        if i >= len(poses):
            raise DataError(scene_dir, f"frame {i} has no pose: the trajectory has only {len(poses)} lines")
        T_wc = check_pose(poses[i], traj, f"pose {i}: ")
        if T_wc is None:  # marked lost (inf/NaN)
            skipped["invalid_pose"] += 1
            lost.append(f"pose {i}")
            continue
        files = {"color": path, "depth": depth_of(i)}
        if label_of(i).is_file():
            files["label"] = label_of(i)
        records.append(FrameRecord(scene_dir.name, f"{i:06d}", i / RENDER_FPS, files, T_wc))
    if not records:
        raise all_poses_lost(traj, lost)
    return records
