"""Callbacks that make the end of training complete: the final weights are validated and saved as last.ckpt."""

from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint


class ValidateFinalStep(Callback):
    """Validate the weights of step trainer.max_steps also when it is not a multiple of val_check_interval.

    Lightning validates when a fit is asked to stop (trainer.should_stop), so the checkpoint callbacks that
    monitor a validation metric (best-*.ckpt) see the final weights too. Epoch-based runs (max_steps <= 0)
    are left as they are.
    """

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs, batch,
                           batch_idx: int) -> None:
        if 0 < trainer.max_steps <= trainer.global_step:
            trainer.should_stop = True


class LastModelCheckpoint(ModelCheckpoint):
    """A ModelCheckpoint (e.g. every_n_train_steps) that also writes its file when training ends.

    Lightning's step-triggered checkpoints skip the final steps when max_steps is not a multiple of
    every_n_train_steps; this one rewrites `filename` with the state of the last step at the end of fit.
    """

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_end(trainer, pl_module)
        if trainer.fast_dev_run or getattr(self, "_last_global_step_saved", None) == trainer.global_step:
            return  # already written at this step by the step trigger
        metrics = {**trainer.callback_metrics, "epoch": torch.tensor(trainer.current_epoch),
                   "step": torch.tensor(trainer.global_step)}
        path = self.format_checkpoint_name(metrics)
        trainer.save_checkpoint(path)
        self._last_global_step_saved = trainer.global_step
        self.last_model_path = self.best_model_path = path
