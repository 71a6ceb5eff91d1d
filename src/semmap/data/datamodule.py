"""LightningDataModule over any RGBDDataset: scene-wise train/val/test splits and class frequencies."""

from __future__ import annotations

import logging

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from semmap.classes import NUM_CLASSES
from semmap.data.base import RGBDDataset, frame_source, read_scene_list
from semmap.data.transforms import TrainAugment, normalize_rgbd
from semmap.errors import ConfigError, DataError

log = logging.getLogger(__name__)


def split_scenes(scenes: list[str], val_fraction: float, test_fraction: float, group: int = 1) -> dict[str, list[str]]:
    """Deterministic split of sorted scene names: the last ones go to test, the ones before to val.

    group > 1: the scenes come in runs of `group` consecutive names that belong together (the synthetic rooms:
    one of every kind in each five), and val and test take whole runs when there are at least three of them;
    with fewer, the split is by scene as for group 1."""
    scenes = sorted(scenes)
    if group > 1 and len(scenes) % group == 0 and len(scenes) // group >= 3:
        blocks = split_scenes([f"{b:06d}" for b in range(len(scenes) // group)], val_fraction, test_fraction)
        return {name: [s for b in sorted(int(v) for v in ids) for s in scenes[b * group:(b + 1) * group]]
                for name, ids in blocks.items()}
    n = len(scenes)
    n_test = round(n * test_fraction) if test_fraction > 0 else 0
    n_val = round(n * val_fraction) if val_fraction > 0 else 0
    if n >= 3:
        n_test, n_val = max(n_test, 1 if test_fraction > 0 else 0), max(n_val, 1 if val_fraction > 0 else 0)
    if n_test + n_val >= n:
        raise ConfigError(f"cannot split {n} scene(s) into train/val/test with fractions {val_fraction}/"
                          f"{test_fraction}: give data splits explicitly")
    train = scenes[: n - n_val - n_test]
    return {"train": train, "val": scenes[len(train): len(train) + n_val], "test": scenes[n - n_test:]}


class SegmentationView(Dataset):
    """Frames as network samples: {'rgbd': (4,H,W), 'label': (H,W), 'rgb', 'depth'}; augmented when train."""

    def __init__(self, frames: RGBDDataset, augment: TrainAugment | None, max_depth: float, seed: int = 0,
                 cache: bool = False):
        self.frames, self.augment, self.max_depth, self.seed = frames, augment, max_depth, seed
        self.epoch = 0
        self.cache = cache
        self._cache: dict[int, tuple[Tensor, Tensor, Tensor]] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def _decoded(self, index: int) -> tuple[Tensor, Tensor, Tensor]:
        """rgb (3,H,W) float, depth (1,H,W) metres, label (H,W) int64 of frame index; decoded once when cached.

        The cache is exact (float32 colour and depth, int16 labels: about 5.5 MB a 480x640 frame), so training
        with it is the same computation as reading the files every time."""
        hit = self._cache.get(index)
        if hit is not None:
            rgb, depth, label = hit
            return rgb, depth, label.long()
        frame = self.frames[index]
        label = frame.label if frame.label is not None else torch.zeros(frame.depth.shape[-2:], dtype=torch.long)
        if self.cache:
            self._cache[index] = (frame.rgb, frame.depth, label.to(torch.int16))
        return frame.rgb, frame.depth, label

    def __getitem__(self, index: int) -> dict:
        if self.augment is not None:
            rgb, depth, label = self._decoded(index)
            rgbd, label = self.augment(rgb, depth, label)
            return {"rgbd": rgbd, "label": label}
        frame = self.frames[index]
        label = frame.label if frame.label is not None else torch.zeros(frame.depth.shape[-2:], dtype=torch.long)
        return {"rgbd": normalize_rgbd(frame.rgb, frame.depth, self.max_depth), "label": label,
                "rgb": frame.rgb, "depth": frame.depth}


class RGBDDataModule(L.LightningDataModule):
    """Train/val/test splits by scene of one dataset.

    splits: {'train': [...], 'val': [...], 'test': [...]} scene names or split-file paths; missing ones are
    filled by a deterministic split with val_fraction / test_fraction (by runs of split_group scenes, see
    split_scenes); validation and test inside training read every eval_every_n-th frame of their scenes.
    cache_frames keeps the decoded training
    frames in memory (in each loader worker; persistent workers keep it across epochs), so only the first
    epoch reads and decodes images.
    """

    def __init__(self, dataset: RGBDDataset, splits: dict | None = None, val_fraction: float = 0.2,
                 test_fraction: float = 0.2, batch_size: int = 8, eval_batch_size: int = 1, num_workers: int = 0,
                 crop_size=(224, 224), scale_area=(0.25, 1.0), flip: bool = True, max_depth: float = 10.0,
                 train_samples_per_epoch: int | None = None, cache_frames: bool = False, split_group: int = 1,
                 eval_every_n: int = 1, augment: bool = True, num_classes: int = NUM_CLASSES,
                 class_focus: float = 0.0):
        super().__init__()
        self.dataset = dataset
        self.max_depth = float(max_depth)
        self.batch_size, self.eval_batch_size, self.num_workers = batch_size, eval_batch_size, num_workers
        # augment=False: whole training frames as they are (debug=overfit: the same batches every time)
        self.augment = TrainAugment(crop_size, scale_area, flip, max_depth, class_focus) if augment else None
        self.num_classes = int(num_classes)
        self.train_samples_per_epoch = train_samples_per_epoch
        self.cache_frames = bool(cache_frames)
        self._train_view: SegmentationView | None = None
        self.split_group = int(split_group)
        self.eval_every_n = int(eval_every_n)
        if self.eval_every_n < 1:
            raise ConfigError(f"eval_every_n must be >= 1, got {eval_every_n}")
        self.splits = self._resolve_splits(splits or {}, val_fraction, test_fraction)
        self._class_counts: torch.Tensor | None = None
        log.info("scenes: train %s, val %s, test %s", self.splits["train"], self.splits["val"], self.splits["test"])

    def _resolve_splits(self, splits: dict, val_fraction: float, test_fraction: float) -> dict[str, list[str]]:
        given = {}
        for name in ("train", "val", "test"):
            value = splits.get(name)
            if value is None:
                continue
            given[name] = read_scene_list(value) if isinstance(value, str) else list(value)
        if len(given) == 3:
            return given
        rest = [s for s in self.dataset.scenes if not any(s in v for v in given.values())]
        auto = split_scenes(rest, 0 if "val" in given else val_fraction, 0 if "test" in given else test_fraction,
                            self.split_group if not given else 1)
        return {name: given.get(name, auto[name]) for name in ("train", "val", "test")}

    def frames(self, split: str) -> RGBDDataset:
        return self.dataset.select_scenes(self.splits[split])

    def class_counts(self) -> torch.Tensor:
        """(num_classes,) int64 pixel count per class over the training split (computed once, at native size)."""
        if self._class_counts is None:
            k = self.num_classes
            counts = torch.zeros(k, dtype=torch.int64)
            train = self.frames("train")
            for i, frame in enumerate(train):
                if frame.label is None:
                    continue
                if int(frame.label.max()) >= k:
                    raise DataError(frame_source(train, i), f"label value {int(frame.label.max())} is not a class id "
                                                            f"of the class set (0..{k - 1}): choose its classes=")
                counts += torch.bincount(frame.label.reshape(-1), minlength=k)
            self._class_counts = counts
        return self._class_counts

    def class_frequencies(self) -> torch.Tensor:
        """(num_classes,) fraction of labelled training pixels per class; index 0 (unlabelled) is 0."""
        counts = self.class_counts().double()
        counts[0] = 0
        total = counts.sum()
        if total == 0:
            raise ConfigError("the training split has no labelled pixels")
        return (counts / total).float()

    def _loader(self, split: str, train: bool) -> DataLoader:
        if train and self.cache_frames:  # one view (and its cache) for every train loader of this datamodule
            if self._train_view is None:
                self._train_view = SegmentationView(self.frames(split), self.augment, self.max_depth, cache=True)
            view = self._train_view
        else:
            view = SegmentationView(self.frames(split), self.augment if train else None, self.max_depth)
        if not train and self.eval_every_n > 1:  # every n-th frame of every val / test scene
            view = torch.utils.data.Subset(view, range(0, len(view), self.eval_every_n))
        sampler = None
        if train and self.train_samples_per_epoch:
            sampler = torch.utils.data.RandomSampler(view, replacement=True, num_samples=self.train_samples_per_epoch)
        return DataLoader(view, batch_size=self.batch_size if train else self.eval_batch_size,
                          shuffle=train and sampler is None, sampler=sampler, num_workers=self.num_workers,
                          drop_last=train and len(view) >= self.batch_size, persistent_workers=self.num_workers > 0)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
