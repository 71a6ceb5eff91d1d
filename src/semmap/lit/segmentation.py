"""LightningModule for segmentation: weighted cross-entropy, confusion-matrix metrics, TensorBoard panels."""

from __future__ import annotations

import logging
from typing import Callable

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics.classification import MulticlassConfusionMatrix

from semmap.class_sets import class_set
from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import ConfigError
from semmap.evaluation.segmentation import metrics_from_confusion
from semmap.lit.losses import inverse_frequency_weights, weighted_cross_entropy
from semmap.lit.panels import panel_row, stack_rows
from semmap.models.checkpoint import META_KEY, segmenter_meta
from semmap.models.inference import predict_logits
from semmap.utils.probabilities import predicted_labels
from semmap.lit.loggers import image_writer

log = logging.getLogger(__name__)


class SegmentationModule(L.LightningModule):
    """Trains a ready `net` (a semmap Segmenter) on {'rgbd', 'label'} batches.

    optimizer: callable(params) -> Optimizer (Hydra `_partial_`); scheduler: callable(optimizer) -> LR scheduler
    or None, stepped every `scheduler_interval`. Class weights come from the datamodule's training split
    (frequency ** -class_weight_power: 1 = inverse frequency, 0.5 = its square root).
    Validation and test run at full frame size through predict_logits and log overall_acc, mean_class_acc,
    miou and the per-class values; checkpoints carry the metadata that load_segmenter needs.
    """

    def __init__(self, net: nn.Module, optimizer: Callable, scheduler: Callable | None = None, *,
                 num_classes: int = NUM_CLASSES, max_depth: float = 10.0, image_size=None, aux_weight: float = 0.4,
                 scheduler_interval: str = "step", class_weighting: bool = True, log_images: int = 4,
                 channels_last: bool = True, class_weight_power: float = 1.0, classes: str = "scannet20",
                 classes_path: str | None = None):
        super().__init__()
        self.classes = class_set(classes, classes_path)
        if num_classes != self.classes.num_classes:
            raise ConfigError(f"num_classes={num_classes}, but the class set {self.classes.name} has "
                              f"{self.classes.num_classes} ids (unlabelled included)")
        if getattr(net, "num_classes", num_classes) != num_classes:
            raise ConfigError(f"the model predicts {net.num_classes} classes but num_classes is {num_classes}")
        image_size = None if image_size is None else [int(v) for v in image_size]
        self.save_hyperparameters({"num_classes": int(num_classes), "max_depth": float(max_depth),
                                   "image_size": image_size, "aux_weight": float(aux_weight),
                                   "scheduler_interval": str(scheduler_interval),
                                   "class_weighting": bool(class_weighting), "log_images": int(log_images),
                                   "channels_last": bool(channels_last),
                                   "class_weight_power": float(class_weight_power)})
        self.net = net
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.register_buffer("class_weights", torch.ones(num_classes))
        self.val_confusion = MulticlassConfusionMatrix(num_classes, ignore_index=UNLABELLED)
        self.test_confusion = MulticlassConfusionMatrix(num_classes, ignore_index=UNLABELLED)
        self.train_losses: list[float] = []
        self.last_metrics: dict[str, dict] = {}
        self._panels: list = []

    # -- setup ---------------------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        if self.hparams.channels_last:  # NHWC: faster convolutions on CPU (oneDNN) and on tensor cores
            self.net.to(memory_format=torch.channels_last)
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if stage == "fit" and self.hparams.class_weighting and datamodule is not None:
            weights = inverse_frequency_weights(datamodule.class_frequencies(),
                                                power=self.hparams.class_weight_power)
            self.class_weights.copy_(weights.to(self.class_weights.device))
            log.info("class weights: %s", {self.classes.names[i]: round(float(w), 3)
                                           for i, w in enumerate(weights) if w > 0})

    # -- training ------------------------------------------------------------------------------
    def _loss(self, logits: Tensor, label: Tensor) -> Tensor:
        logits = F.interpolate(logits, size=label.shape[-2:], mode="bilinear", align_corners=False)
        return weighted_cross_entropy(logits, label, self.class_weights)

    def _input(self, rgbd: Tensor) -> Tensor:
        return rgbd.contiguous(memory_format=torch.channels_last) if self.hparams.channels_last else rgbd

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        # batches hold RGB-D; an RGB model takes the first in_channels channels, as Predictor does at evaluation
        rgbd = batch["rgbd"][:, : int(getattr(self.net, "in_channels", batch["rgbd"].shape[1]))]
        outputs = self.net.forward_train(self._input(rgbd))
        loss = main = self._loss(outputs["out"], batch["label"])
        if "aux" in outputs and self.hparams.aux_weight > 0:
            aux = self._loss(outputs["aux"], batch["label"])
            loss = main + self.hparams.aux_weight * aux
            self.log("train/loss_aux", aux, on_step=True, on_epoch=False)
        self.log("train/loss", loss, on_step=True, on_epoch=False, prog_bar=True)
        self.log("train/loss_main", main, on_step=True, on_epoch=False)
        self.train_losses.append(float(loss.detach()))
        return loss

    # -- validation and test -------------------------------------------------------------------
    def _eval_step(self, batch: dict, batch_idx: int, confusion: MulticlassConfusionMatrix, prefix: str) -> None:
        logits = predict_logits(self.net, self._input(batch["rgbd"]))
        label = batch["label"]
        pred = predicted_labels(logits, dim=1)
        confusion.update(pred, label)
        self.log(f"{prefix}/loss", weighted_cross_entropy(logits, label, self.class_weights),
                 on_step=False, on_epoch=True, sync_dist=True, batch_size=label.shape[0])
        if batch_idx < self.hparams.log_images and self.trainer.is_global_zero and "rgb" in batch:
            self._panels.append(panel_row(batch["rgb"][0], batch["depth"][0], label[0], pred[0],
                                          self.hparams.max_depth, stride=max(1, label.shape[-1] // 320),
                                          palette=self.classes.palette))

    def _eval_epoch_end(self, confusion: MulticlassConfusionMatrix, prefix: str) -> None:
        cm = confusion.compute().cpu()
        confusion.reset()
        metrics = metrics_from_confusion(cm)
        for key in ("overall_acc", "mean_class_acc", "miou"):
            self.log(f"{prefix}/{key}", metrics[key], prog_bar=key == "mean_class_acc")
        for i in range(1, self.classes.num_classes):
            for key, values in (("acc", metrics["class_acc"]), ("iou", metrics["class_iou"])):
                if not torch.isnan(values[i]):
                    self.log(f"{prefix}/{key}/{self.classes.names[i]}", float(values[i]))
        self.last_metrics[prefix] = {"confusion": cm, "global_step": int(self.global_step), **metrics}
        if self._panels and self.trainer.is_global_zero:
            writer = image_writer(self.loggers)
            if writer is not None:
                writer.add_image(f"{prefix}/rgb_depth_truth_prediction", stack_rows(self._panels),
                                 self.global_step, dataformats="HWC")
        self._panels = []

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, self.val_confusion, "val")

    def on_validation_epoch_end(self) -> None:
        self._eval_epoch_end(self.val_confusion, "val")

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, self.test_confusion, "test")

    def on_test_epoch_end(self) -> None:
        self._eval_epoch_end(self.test_confusion, "test")

    # -- optimisation --------------------------------------------------------------------------
    def configure_optimizers(self):
        optimizer = self.optimizer_factory(params=self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer=optimizer)
        if isinstance(scheduler, torch.optim.lr_scheduler.PolynomialLR) and scheduler.total_iters <= 0:
            raise ConfigError(f"the poly scheduler decays over total_iters={scheduler.total_iters} steps: it needs "
                              f"trainer.max_steps > 0 (or scheduler.total_iters > 0); for training by epochs "
                              f"choose scheduler=constant")
        return {"optimizer": optimizer,
                "lr_scheduler": {"scheduler": scheduler, "interval": self.hparams.scheduler_interval}}

    # -- checkpoints ---------------------------------------------------------------------------
    def checkpoint_meta(self) -> dict:
        extra = {}
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if datamodule is not None and hasattr(datamodule, "splits"):
            extra["splits"] = {k: list(v) for k, v in datamodule.splits.items()}
            extra["dataset"] = getattr(datamodule.dataset, "name", None)
        return segmenter_meta(self.net, max_depth=self.hparams.max_depth, image_size=self.hparams.image_size,
                              prefix="net.", classes=self.classes.record(), **extra)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[META_KEY] = self.checkpoint_meta()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        meta = checkpoint.get(META_KEY) or {}
        spec = getattr(self.net, "spec", {})
        if meta and (meta.get("builder") != spec.get("builder") or meta.get("kwargs") != spec.get("kwargs")):
            raise ConfigError(f"the checkpoint holds {meta.get('arch')} {meta.get('kwargs')}, but the config builds "
                              f"{spec.get('builder', '?').rsplit('.', 1)[-1]} {spec.get('kwargs')}")
