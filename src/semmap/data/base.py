"""What every dataset shares: frame records, scene selection, subsampling, resizing, skip counts."""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from semmap.errors import ConfigError, DataError
from semmap.formats.trajectory import lost_pose_mask
from semmap.geometry.se3 import rigid_problem
from semmap.types import Intrinsics, RGBDFrame
from semmap.utils.io import read_matrix, read_text

log = logging.getLogger(__name__)


@dataclass
class FrameRecord:
    """Where one frame's files are, and what was read up front (pose, timestamp)."""

    scene: str
    frame_id: str
    timestamp: float
    files: dict[str, Path]
    T_wc: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def check_image_size(image_size) -> tuple[int, int] | None:
    if image_size is None:
        return None
    size = tuple(int(v) for v in image_size)
    if len(size) != 2 or min(size) < 8:
        raise ConfigError(f"data.image_size must be [H, W] with both at least 8, got {list(image_size)}")
    return size


def check_every_n(every_n) -> int:
    if int(every_n) != every_n or every_n < 1:
        raise ConfigError(f"data.every_n must be a whole number >= 1, got {every_n}")
    return int(every_n)


def check_pose(T_wc: np.ndarray, path: Path, where: str = "") -> np.ndarray | None:
    """A camera-to-world pose (4,4) read from `path` -> itself, or None where it is marked lost (no finite value in
    its top 3x4: ScanNet writes -inf where tracking was lost). Anything else that is not a rigid transform under
    the one rule for poses (`semmap.geometry.se3.rigid_mask`) is a DataError naming the file (`where`: a prefix
    such as "line 3: ")."""
    T_wc = np.asarray(T_wc, dtype=np.float64)
    if lost_pose_mask(T_wc):
        return None
    problem = rigid_problem(torch.from_numpy(T_wc))
    if problem is not None:
        raise DataError(path, where + problem)
    return T_wc


def read_pose(path: Path, what: str = "pose file") -> np.ndarray | None:
    """A 4x4 pose file -> the pose, or None where it is marked lost (see `check_pose`)."""
    return check_pose(read_matrix(path, (4, 4), what), path)


def all_poses_lost(folder: Path, names: list[str]) -> DataError:
    """The error for a scene none of whose frames has a usable pose: `names` are the lost ones (files or lines)."""
    shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
    return DataError(folder, f"every pose of the scene is marked lost (-inf or NaN): all {len(names)} read "
                             f"({shown}); the scene has no frame with a pose")


def check_intrinsics(K: Intrinsics, source: Path | str) -> Intrinsics:
    """K, or an error naming where it came from: a file (DataError) or a setting such as data.intrinsics
    (ConfigError). The rule is `Intrinsics.problem`; every loader passes its intrinsics through here."""
    problem = K.problem()
    if problem is None:
        return K
    if isinstance(source, Path):
        raise DataError(source, f"impossible intrinsics: {problem}")
    raise ConfigError(f"{source}: impossible intrinsics: {problem}")


def intrinsics_from_matrix(M: np.ndarray, size: tuple[int, int], path: Path) -> Intrinsics:
    """A camera matrix read from `path` ((3,3), or the top left of a 4x4) for images of size (H, W) ->
    Intrinsics, refusing one that is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] of a possible camera."""
    M = np.asarray(M, dtype=np.float64)[:3, :3]
    K = check_intrinsics(Intrinsics.from_matrix(M, size[1], size[0]), path)
    if not np.isfinite(M).all():
        raise DataError(path, "impossible intrinsics: the camera matrix holds values that are not finite")
    if np.abs(M[2] - [0, 0, 1]).max() > 1e-9 or M[1, 0] != 0 or abs(M[0, 1]) > 1e-6 * abs(M[0, 0]):
        rows = "; ".join(" ".join(f"{v:g}" for v in row) for row in M)
        raise DataError(path, f"not a pinhole camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: {rows}")
    return K


def intrinsics_setting(values, size: tuple[int, int], key: str = "data.intrinsics") -> Intrinsics:
    """[fx, fy, cx, cy] given as a setting, for images of size (H, W) -> Intrinsics, or a ConfigError naming key."""
    try:
        fx, fy, cx, cy = (float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(f"{key} must be [fx, fy, cx, cy] (4 numbers), got {values}") from None
    return check_intrinsics(Intrinsics(fx, fy, cx, cy, int(size[1]), int(size[0])), key)


def resize_frame(frame: RGBDFrame, image_size: tuple[int, int] | None) -> RGBDFrame:
    """Resize rgb (area/bilinear), depth and label (nearest) to image_size [H,W], scaling K to match."""
    if image_size is None or tuple(image_size) == (frame.height, frame.width):
        return frame
    height, width = image_size
    shrink = height * width < frame.height * frame.width
    rgb = cv2.resize(frame.rgb.permute(1, 2, 0).numpy(), (width, height),
                     interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    depth = cv2.resize(frame.depth[0].numpy(), (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    label = None
    if frame.label is not None:
        label = cv2.resize(frame.label.numpy().astype(np.int32), (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
        label = torch.from_numpy(label.astype(np.int64))
    K = frame.intrinsics.resized(height, width).K
    return frame.with_(rgb=torch.from_numpy(np.clip(rgb, 0, 1)).permute(2, 0, 1).contiguous(),
                       depth=torch.from_numpy(depth)[None], label=label, K=K)


def make_frame(rgb: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics, record: FrameRecord,
               label: np.ndarray | None) -> RGBDFrame:
    """Arrays in the depth camera's grid -> RGBDFrame. rgb (H,W,3) uint8, depth_m (H,W), label (H,W)."""
    return RGBDFrame(
        rgb=torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0),
        depth=torch.from_numpy(np.ascontiguousarray(depth_m, dtype=np.float32))[None],
        K=intrinsics.K,
        T_wc=None if record.T_wc is None else torch.from_numpy(record.T_wc.astype(np.float64)),
        label=None if label is None else torch.from_numpy(np.ascontiguousarray(label, dtype=np.int64)),
        timestamp=float(record.timestamp),
        frame_id=record.frame_id,
        scene=record.scene,
    )


class RGBDDataset(Dataset):
    """Frames of one or more scenes; `dataset[i]` is an RGBDFrame at `image_size` (or native size).

    Subclasses list their frames as FrameRecords and implement `load_native(record)`.
    """

    name = "rgbd"
    has_labels = False
    classes = "scannet20"  # the class set of its labels (ScanNet and NYUv2 also give nyu40, ADE20K its own)

    def __init__(self, records: list[FrameRecord], image_size=None, skipped: Counter | None = None):
        self.records = list(records)
        self.image_size = check_image_size(image_size)
        self.skipped: Counter = Counter(skipped or {})
        for reason, count in self.skipped.items():
            if count:
                log.warning("%s: skipped %d frame(s): %s", self.name, count, reason)

    # -- what subclasses provide ---------------------------------------------------------------
    def load_native(self, record: FrameRecord) -> RGBDFrame:
        raise NotImplementedError

    # -- the Dataset protocol ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> RGBDFrame:
        return resize_frame(self.load_native(self.records[index]), self.image_size)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    @property
    def scenes(self) -> list[str]:
        return sorted({r.scene for r in self.records})

    def select_scenes(self, scenes) -> "RGBDDataset":
        """A view of the same dataset restricted to some scenes (in the given order)."""
        known = set(self.scenes)
        missing = [s for s in scenes if s not in known]
        if missing:
            raise ConfigError(f"{self.name}: unknown scene(s) {missing}; available: {sorted(known)}")
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        order = {s: i for i, s in enumerate(scenes)}
        clone.records = sorted((r for r in self.records if r.scene in order), key=lambda r: order[r.scene])
        clone.skipped = Counter()
        return clone

    def frame_indices(self, scene: str) -> list[int]:
        return [i for i, r in enumerate(self.records) if r.scene == scene]


def frame_source(dataset, index: int) -> str:
    """The file a frame came from (its depth image where known), for error messages."""
    records = getattr(dataset, "records", None)
    record = records[index] if records is not None else None
    if record is not None and record.files:
        return str(record.files.get("depth") or next(iter(record.files.values())))
    return f"frame {index}"


def subsample(items: list, every_n: int) -> list:
    return items[:: check_every_n(every_n)]


def select_scene_dirs(root: Path, scenes, has_frames) -> list[Path]:
    """Scene folders under root: the listed names, or every child folder for which has_frames(dir)."""
    if scenes is not None:
        if isinstance(scenes, str):
            scenes = [scenes]
        dirs = [root / s for s in scenes]
        for d in dirs:
            if not d.is_dir():
                raise DataError(d, "scene folder not found")
        return dirs
    dirs = sorted(d for d in root.iterdir() if d.is_dir() and has_frames(d))
    if not dirs:
        raise DataError(root, "no scenes found under this folder")
    return dirs


def read_scene_list(path: str | Path) -> list[str]:
    """A split file: one scene name per line (blank lines and # comments ignored)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "scene list (split file) not found")
    names = [line.split("#")[0].strip() for line in read_text(path, "scene list").splitlines()]
    names = [n for n in names if n]
    if not names:
        raise DataError(path, "scene list is empty")
    return names


def check_class_ids(label: np.ndarray, path: Path, num_classes: int = 21) -> np.ndarray:
    """Refuse label images whose values are not class ids 0..num_classes-1 (they need a label map)."""
    if label.size and (label.min() < 0 or label.max() >= num_classes):
        raise DataError(path, f"label values {label.min()}..{label.max()} are not class ids 0..{num_classes - 1}; "
                              "give a label map (data.label_map) for this dataset")
    return label


def natural_key(name: str):
    """Sort key that orders 'frame2' before 'frame10'."""
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]

