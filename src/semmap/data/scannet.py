"""ScanNet's exported layout: <scene>/{color,depth,pose,intrinsic,label-filt}/, raw label ids via the TSV."""

from __future__ import annotations

import csv
import io
from collections import Counter
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import torch

from semmap.classes import nyu40_to_class_lut
from semmap.data.base import (FrameRecord, RGBDDataset, all_poses_lost, intrinsics_from_matrix, make_frame,
                              natural_key, read_pose, read_scene_list, select_scene_dirs, subsample)
from semmap.errors import ConfigError, DataError
from semmap.geometry.projection import pixel_rays
from semmap.types import Intrinsics
from semmap.utils.io import (read_image_size, read_label_png, read_matrix, read_rgb, read_text, read_uint16_png,
                             require_dir)

SCANNET_FPS = 30.0
TSV_NAME = "scannetv2-labels.combined.tsv"
MAX_RAW_ID = 1_000_000  # ScanNet's raw ids stay below 2000; the lookup table is this long at most


LABEL_SETS = ("scannet20", "nyu40")  # the class sets ScanNet's label TSV gives (through its nyu40id column)


def check_label_set(classes: str, what: str) -> str:
    if classes not in LABEL_SETS:
        raise ConfigError(f"{what} is labelled through ScanNet's nyu40id column: classes=scannet20 (the 40 mapped to "
                          f"20) or classes=nyu40, not classes={classes}")
    return classes


def read_label_tsv(path: str | Path, classes: str = "scannet20") -> np.ndarray:
    """ScanNet label TSV -> lookup table raw label id -> class id (unmapped ids -> 0): of scannet20 (0..20, through
    the NYU 40 -> 20 mapping) or of nyu40 (the TSV's nyu40id itself)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "ScanNet label TSV not found (set data.label_map)")
    reader = csv.reader(io.StringIO(read_text(path, "label TSV"), newline=""), delimiter="\t")
    try:
        header = next(reader, None)
        if header is None:
            raise DataError(path, "label TSV is empty")
        missing = [c for c in ("id", "nyu40id") if c not in header]
        if missing:
            raise DataError(path, f"label TSV lacks column(s) {missing}; header is {header[:6]}...")
        i_id, i_nyu = header.index("id"), header.index("nyu40id")
        pairs = []
        for line_no, row in enumerate(reader, start=2):
            if not row:
                continue
            try:
                pairs.append((int(row[i_id]), int(row[i_nyu]) if row[i_nyu].strip() else 0))
            except (ValueError, IndexError):
                raise DataError(path, f"line {line_no}: id and nyu40id must be whole numbers") from None
    except csv.Error as error:
        raise DataError(path, f"label TSV is not a tab-separated table (line {reader.line_num}: {error})") from None
    ids = [raw for raw, _ in pairs]
    if min(ids, default=0) < 0 or max(ids, default=0) > MAX_RAW_ID:
        raise DataError(path, f"label TSV ids must be 0..{MAX_RAW_ID}, found {min(ids)}..{max(ids)}")
    if not pairs:
        raise DataError(path, "label TSV has a header but no rows")
    nyu_lut = nyu40_to_class_lut() if check_label_set(classes, str(path)) == "scannet20" else np.arange(41)
    lut = np.zeros(max(raw for raw, _ in pairs) + 1, dtype=np.int64)
    for raw, nyu in pairs:
        lut[raw] = nyu_lut[nyu] if 0 <= nyu < len(nyu_lut) else 0
    return lut


@lru_cache(maxsize=8)
def _cached_tsv(path: str, classes: str = "scannet20") -> np.ndarray:
    return read_label_tsv(path, classes)


def apply_lut(raw: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Raw ids (H,W) -> class ids through lut; ids beyond the table are unlabelled."""
    out = np.zeros_like(raw, dtype=np.int64)
    inside = raw < len(lut)
    out[inside] = lut[raw[inside]]
    return out


def registration_maps(K_from: Intrinsics, K_to: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of camera K_to, where the same ray lands in camera K_from (co-located cameras)."""
    rays = pixel_rays(K_to.K, K_to.height, K_to.width, dtype=torch.float32).numpy()  # (H,W,2) x/z, y/z
    map_x = rays[..., 0] * np.float32(K_from.fx) + np.float32(K_from.cx)
    map_y = rays[..., 1] * np.float32(K_from.fy) + np.float32(K_from.cy)
    return map_x.astype(np.float32), map_y.astype(np.float32)


class ScanNetDataset(RGBDDataset):
    """ScanNet exported scenes. Colour and labels are registered to the depth camera's grid."""

    name = "scannet"

    def __init__(self, root, scenes=None, split_file=None, every_n: int = 1, image_size=None,
                 label_map: str | Path | None = None, load_labels: bool = True, depth_scale: float = 1000.0,
                 classes: str = "scannet20"):
        self.root = require_dir(root, "ScanNet root")
        self.classes = check_label_set(str(classes), f"ScanNet data ({root})")
        if scenes is None and split_file is not None:
            scenes = read_scene_list(split_file)
        self.depth_scale = float(depth_scale)
        self.load_labels = load_labels
        self.label_map = Path(label_map) if label_map is not None else self.root / TSV_NAME
        self.intrinsics: dict[str, tuple[Intrinsics, Intrinsics]] = {}
        skipped: Counter = Counter()
        records = []
        for scene_dir in select_scene_dirs(self.root, scenes, lambda d: (d / "color").is_dir()):
            records += self._scene_records(scene_dir, every_n, skipped)
        self.has_labels = load_labels and any("label" in r.files for r in records)
        if self.has_labels:
            _cached_tsv(str(self.label_map), self.classes)  # fail early on a bad TSV
        super().__init__(records, image_size, skipped)

    def _scene_records(self, scene_dir: Path, every_n: int, skipped: Counter) -> list[FrameRecord]:
        for sub in ("color", "depth", "pose", "intrinsic"):
            require_dir(scene_dir / sub, f"ScanNet '{sub}' folder")
        ids = sorted((p.stem for p in (scene_dir / "color").glob("*.jpg")), key=natural_key)
        if not ids:
            raise DataError(scene_dir / "color", "no colour frames (*.jpg)")
        records, lost = [], []
        for frame_id in subsample(ids, every_n):
            pose_path = scene_dir / "pose" / f"{frame_id}.txt"
            T_wc = read_pose(pose_path)  # None: lost tracking (-inf), a frame without pose; not rigid: an error
            if T_wc is None:
                skipped["invalid_pose"] += 1
                lost.append(pose_path.name)
                continue
            files = {"color": scene_dir / "color" / f"{frame_id}.jpg", "depth": scene_dir / "depth" / f"{frame_id}.png"}
            label_path = scene_dir / "label-filt" / f"{frame_id}.png"
            if self.load_labels and label_path.is_file():
                files["label"] = label_path
            timestamp = int(frame_id) / SCANNET_FPS if frame_id.isdigit() else float(len(records))
            records.append(FrameRecord(scene_dir.name, frame_id, timestamp, files, T_wc))
        if not records:
            raise all_poses_lost(scene_dir / "pose", lost)
        self.intrinsics[scene_dir.name] = self._scene_intrinsics(scene_dir, records[0])
        return records

    @staticmethod
    def _scene_intrinsics(scene_dir: Path, first: FrameRecord) -> tuple[Intrinsics, Intrinsics]:
        """Colour and depth intrinsics of a scene, checked against the size of its first frame's images."""
        sizes = {"color": read_image_size(first.files["color"], "colour image"),
                 "depth": read_image_size(first.files["depth"], "depth image")}
        cameras = []
        for name, what, size in (("intrinsic_color.txt", "colour intrinsics", sizes["color"]),
                                 ("intrinsic_depth.txt", "depth intrinsics", sizes["depth"])):
            path = scene_dir / "intrinsic" / name
            cameras.append(intrinsics_from_matrix(read_matrix(path, (4, 4), what), size, path))
        return cameras[0], cameras[1]

    def load_native(self, record: FrameRecord):
        depth_raw = read_uint16_png(record.files["depth"], "depth image")
        rgb = read_rgb(record.files["color"])
        K_c, K_d = self.intrinsics[record.scene]
        if rgb.shape[:2] != (K_c.height, K_c.width):
            raise DataError(record.files["color"], f"colour image is {rgb.shape[1]}x{rgb.shape[0]}, "
                                                   f"other frames of the scene are {K_c.width}x{K_c.height}")
        if depth_raw.shape != (K_d.height, K_d.width):
            raise DataError(record.files["depth"], f"depth image is {depth_raw.shape[1]}x{depth_raw.shape[0]}, "
                                                   f"other frames of the scene are {K_d.width}x{K_d.height}")
        map_x, map_y = _maps(K_c, K_d)
        registered = rgb.shape[:2] != depth_raw.shape or K_c != K_d  # colour camera != depth camera
        if registered:
            rgb = cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        label = None
        if "label" in record.files:
            raw = read_label_png(record.files["label"])
            if raw.shape == (K_c.height, K_c.width):  # labels are drawn on the colour image
                if registered:
                    raw = cv2.remap(raw.astype(np.float32), map_x, map_y, cv2.INTER_NEAREST,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(np.int64)
            elif raw.shape == depth_raw.shape:  # already on the depth grid
                pass
            else:
                raise DataError(record.files["label"], f"label image is {raw.shape[1]}x{raw.shape[0]}: neither the "
                                                       "colour nor the depth resolution")
            label = apply_lut(raw, _cached_tsv(str(self.label_map), self.classes))
        depth_m = depth_raw.astype(np.float32) / self.depth_scale
        return make_frame(rgb, depth_m, K_d, record, label)


@lru_cache(maxsize=16)
def _maps(K_c: Intrinsics, K_d: Intrinsics):
    return registration_maps(K_c, K_d)

