"""The Sem-SLAM field fitted with Lightning over known poses: patches of rays in, the paper's losses out."""

from __future__ import annotations

import logging
import math
import time

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset

from semmap.class_sets import SCANNET20, ClassSet
from semmap.classes import PALETTE, colorize
from semmap.errors import SemmapError
from semmap.lit.panels import depth_colours, stack_rows
from semmap.neural.batch import FieldView, RayBatch, sample_patches
from semmap.neural.checkpoint import META_KEY, field_meta
from semmap.neural.evaluate import score_views
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.neural.optimise import Sampling, make_optimizer, step_losses
from semmap.utils.probabilities import predicted_labels
from semmap.lit.loggers import image_writer

log = logging.getLogger(__name__)


class TrainingDiverged(SemmapError):
    """A loss became NaN or infinite; the last checkpoint written before it is kept."""


class PatchStream(IterableDataset):
    """An endless stream of RayBatch, `patches` patches of `size` x `size` pixels from random training views."""

    def __init__(self, views: list[FieldView], patches: int, size: int, seed: int = 0):
        self.views, self.patches, self.size, self.seed = views, patches, size, seed

    def __iter__(self):
        generator = torch.Generator().manual_seed(self.seed)
        while True:
            yield sample_patches(self.views, self.patches, self.size, generator)


class FieldViews(L.LightningDataModule):
    """Training views as ray patches; validation: one held-out view per step (its index)."""

    def __init__(self, train: list[FieldView], val: list[FieldView], patches: int = 16, patch_size: int = 8,
                 seed: int = 0):
        super().__init__()
        self.train_views, self.val_views = train, val
        self.patches, self.patch_size, self.seed = patches, patch_size, seed

    def train_dataloader(self):
        return DataLoader(PatchStream(self.train_views, self.patches, self.patch_size, self.seed), batch_size=None)

    def val_dataloader(self):
        return DataLoader(list(range(len(self.val_views))), batch_size=None)


def panel(view: FieldView, labels: torch.Tensor, rendered: dict, max_depth: float,
          palette: np.ndarray = PALETTE) -> np.ndarray:
    """Input colour, depth and labels over the rendered colour, depth and semantics: (2H, 3W, 3) uint8."""
    to_u8 = lambda x: (x.detach().cpu().permute(1, 2, 0).clamp(0, 1).numpy() * 255).astype(np.uint8)  # noqa: E731
    given = torch.where(view.labelled, predicted_labels(view.probs, dim=0), torch.zeros_like(labels))
    top = np.concatenate([to_u8(view.rgb), depth_colours(view.depth, max_depth), colorize(given, palette)], axis=1)
    depth = torch.where(rendered["hit"], rendered["depth"], torch.zeros_like(rendered["depth"]))
    bottom = np.concatenate([to_u8(rendered["rgb"]), depth_colours(depth, max_depth), colorize(labels, palette)], axis=1)
    return np.concatenate([top, bottom], axis=0)


class SemSLAMModule(L.LightningModule):
    """Fits `field` (a SemanticField) to ray batches; validation renders held-out views at `eval_scale`."""

    def __init__(self, field: SemanticField, sampling: Sampling, weights: LossWeights, *, grid_lr: float = 0.01,
                 network_lr: float = 0.001, eval_scale: float = 0.5, min_opacity: float = 0.5, log_images: int = 2,
                 max_depth: float = 10.0, meta: dict | None = None, classes: ClassSet = SCANNET20):
        super().__init__()
        self.field, self.sampling, self.weights = field, sampling, weights
        self.grid_lr, self.network_lr = grid_lr, network_lr
        self.eval_scale, self.min_opacity, self.log_images, self.max_depth = eval_scale, min_opacity, log_images, max_depth
        self.meta = dict(meta or {})
        self.classes = classes  # names and colours of the field's classes (the panels, the per-class metrics)
        self.step_seconds: list[float] = []
        self.train_losses: list[float] = []
        self.first_terms: dict[str, float] = {}
        self.last_terms: dict[str, float] = {}
        self.last_val: dict = {}
        self._val_indices: list[int] = []
        self._t0 = 0.0

    def on_train_batch_start(self, batch, batch_idx):
        self._t0 = time.perf_counter()

    def training_step(self, batch: RayBatch, batch_idx: int):
        terms = step_losses(self.field, batch, self.sampling, self.weights)
        bad = [k for k, v in terms.items() if not bool(torch.isfinite(v))]
        if bad:
            raise TrainingDiverged(f"the Sem-SLAM loss became non-finite at step {self.global_step} "
                                   f"({', '.join(bad)}); the last checkpoint written before it is kept: lower the "
                                   "learning rates (mapper.grid_lr, mapper.network_lr)")
        values = {k: float(v.detach()) for k, v in terms.items()}
        if not self.first_terms:
            self.first_terms = values
        self.last_terms = values
        self.train_losses.append(values["total"])
        for key, value in terms.items():
            self.log(f"train/{key}", value, on_step=True, on_epoch=False, prog_bar=key == "total")
        self.log("train/alpha_geo", float(self.field.alpha_geo.detach()), on_step=True, on_epoch=False)
        return terms["total"]

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.step_seconds.append(time.perf_counter() - self._t0)

    def validation_step(self, index: int, batch_idx: int) -> None:
        self._val_indices.append(int(index))

    def on_validation_epoch_end(self) -> None:
        views = [self.trainer.datamodule.val_views[i] for i in self._val_indices]
        self._val_indices = []
        if not views:
            return
        scores = score_views(self.field, views, self.sampling, self.eval_scale, self.min_opacity)
        metrics = scores.metrics(list(self.classes.names))
        self.last_val = {**metrics, "global_step": int(self.global_step)}
        for key in ("miou", "input_miou", "depth_l1", "psnr", "coverage"):
            if not math.isnan(metrics[key]):
                self.log(f"val/{key}", metrics[key], prog_bar=key in ("miou", "depth_l1"))
        writer = image_writer(self.loggers)
        if writer is not None and self.log_images:
            rows = [panel(v, labels, r, self.max_depth, self.classes.palette)
                    for v, labels, r in scores.renders[:self.log_images]]
            writer.add_image("val/input_over_rendered", stack_rows(rows), self.global_step, dataformats="HWC")

    def configure_optimizers(self):
        return make_optimizer(self.field, self.grid_lr, self.network_lr)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[META_KEY] = field_meta(self.field, **self.meta)
