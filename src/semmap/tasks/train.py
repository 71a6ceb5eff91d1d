"""train.py's task: fit a segmenter with Lightning, test the best checkpoint, write report.json."""

from __future__ import annotations

import logging
import math
import warnings
from pathlib import Path

import torch
from hydra.utils import get_class, instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf

from semmap.errors import ConfigError, DataError
from semmap.evaluation.segmentation import summary_block
from semmap.lit.loggers import build_loggers, log_dirs
from semmap.models.checkpoint import read_checkpoint
from semmap.utils.io import write_json_atomic

log = logging.getLogger(__name__)


def check_resume(path: str | Path, net) -> Path:
    """A checkpoint to resume from must exist, be ours and hold the architecture the config builds."""
    path = Path(path)
    meta = read_checkpoint(path)["semmap"]
    if meta.get("builder") != net.spec["builder"] or meta.get("kwargs") != net.spec["kwargs"]:
        raise DataError(path, f"holds {meta.get('arch')} {meta.get('kwargs')}, but the config builds "
                              f"{net.arch} {net.spec['kwargs']}: choose the matching model= / experiment=")
    return path


def resume_path(ckpt_path, output_dir: Path) -> Path | None:
    """The checkpoint to resume from: ckpt_path=last is the run folder's checkpoints/last.ckpt (the run then goes
    on in that folder: checkpoints and TensorBoard curves continue); any other value is the path itself."""
    if not ckpt_path:
        return None
    if str(ckpt_path) != "last":
        return Path(ckpt_path)
    path = output_dir / "checkpoints" / "last.ckpt"
    if not path.is_file():
        raise ConfigError(f"ckpt_path=last resumes {path}, which does not exist: give output_dir=the folder of "
                          "the run to resume, or ckpt_path=PATH/last.ckpt")
    return path


def run_outputs(output_dir: Path, logger) -> list[Path]:
    """The folders a training run fills: DIR/checkpoints and the logger's folder (DIR/tensorboard), those inside
    the run folder only."""
    folders = [output_dir / "checkpoints"]
    for log_dir in log_dirs(logger):
        if log_dir.resolve() != output_dir.resolve() and log_dir.resolve().is_relative_to(output_dir.resolve()):
            folders.append(log_dir)
    return folders


def snapshot(folders: list[Path]) -> set[Path]:
    """Every path under the folders (and the folders themselves) that exists now."""
    found = set()
    for folder in folders:
        if folder.exists():
            found |= {folder, *folder.rglob("*")}
    return found


def remove_new(folders: list[Path], before: set[Path]) -> list[Path]:
    """Remove what appeared under the folders since `before` (snapshot): files, then folders left empty."""
    removed = []
    for folder in folders:
        if not folder.exists():
            continue
        paths = sorted({folder, *folder.rglob("*")} - before, key=lambda p: len(p.parts), reverse=True)
        for path in paths:
            if path.is_dir() and not path.is_symlink():
                if not any(path.iterdir()):
                    path.rmdir()
                    removed.append(path)
            else:
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def run(cfg: DictConfig, output_dir: Path) -> dict:
    datamodule = instantiate(cfg.datamodule)
    net = instantiate(cfg.model)
    scheduler = instantiate(cfg.scheduler) if cfg.get("scheduler") else None
    module = instantiate(cfg.module)(net=net, optimizer=instantiate(cfg.optimizer), scheduler=scheduler)
    resume = resume_path(cfg.get("ckpt_path"), output_dir)
    ckpt_path = check_resume(resume, net) if resume else None
    if ckpt_path is not None:  # resuming into the folder that holds the checkpoint is the point, not a mistake
        warnings.filterwarnings("ignore", message=r"Checkpoint directory .* exists and is not empty")

    # Paths come from the run folder (which DDP child processes share), not from interpolated strings.
    callbacks = []
    for name, callback_cfg in (cfg.get("callbacks") or {}).items():
        if callback_cfg is None:
            continue
        target = callback_cfg.get("_target_")
        is_checkpoint = bool(target) and issubclass(get_class(str(target)), ModelCheckpoint)
        extra = {"dirpath": str(output_dir / "checkpoints")} if is_checkpoint else {}
        callbacks.append(instantiate(callback_cfg, **extra))
    logger = build_loggers(cfg.get("logger"), output_dir)
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger, default_root_dir=str(output_dir))

    # A run that fails (bad data, Ctrl-C) before its first step leaves no TensorBoard events or checkpoints
    outputs = run_outputs(output_dir, logger)
    before = snapshot(outputs)
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=str(ckpt_path) if ckpt_path else None)
    except BaseException:
        saved = any(p.suffix == ".ckpt" for p in snapshot(outputs[:1]) - before)
        if not getattr(module, "train_losses", None) and not saved and trainer.is_global_zero:
            removed = remove_new(outputs, before)
            log.info("the run failed before its first step; removed what it wrote: %s",
                     ", ".join(str(p) for p in removed) or "nothing")
        raise
    checkpoint = trainer.checkpoint_callback
    best = checkpoint.best_model_path if checkpoint is not None else ""
    if cfg.task.get("test", True):
        trainer.test(module, datamodule=datamodule, ckpt_path=best or None, verbose=False)

    report = {
        "arch": net.arch, "model": net.spec["kwargs"], "params": sum(p.numel() for p in net.parameters()),
        "global_step": int(trainer.global_step), "epochs": int(trainer.current_epoch),
        "best_checkpoint": best or None,
        "last_checkpoint": str(output_dir / "checkpoints" / "last.ckpt")
        if (output_dir / "checkpoints" / "last.ckpt").exists() else None,
        "best_val_mean_class_acc": _score(checkpoint),
        "resumed_from": str(ckpt_path) if ckpt_path else None,
        "optimizer": OmegaConf.to_container(cfg.optimizer, resolve=True),
        "train_loss_first": _mean(module.train_losses[:10]), "train_loss_last": _mean(module.train_losses[-10:]),
        "splits": datamodule.splits,
    }
    for split in ("val", "test"):
        if split in module.last_metrics:
            report[split] = summary_block(module.last_metrics[split]["confusion"], module.classes.names)
    if "val" in module.last_metrics:  # the latest validation during fit: of the weights at that step
        val_step = module.last_metrics["val"]["global_step"]
        report["val_weights"] = "last" if val_step == trainer.global_step else f"step {val_step}"
        report["val_step"] = val_step
    if "test" in module.last_metrics:
        report["test_weights"] = "best" if best else "last"
        report["test_checkpoint"] = best or None
    if trainer.is_global_zero:
        write_json_atomic(output_dir / "report.json", report)
        _print_summary(report, output_dir)
    return report


def _score(checkpoint) -> float | None:
    score = getattr(checkpoint, "best_model_score", None)
    if score is None:
        return None
    score = float(score.item() if isinstance(score, torch.Tensor) else score)
    return None if math.isnan(score) else score


def _print_summary(report: dict, output_dir: Path) -> None:
    lines = [f"trained {report['arch']} for {report['global_step']} steps: loss "
             f"{report['train_loss_first'] or float('nan'):.3f} -> {report['train_loss_last'] or float('nan'):.3f}"]
    for split in ("val", "test"):
        if split in report:
            m = report[split]
            lines.append(f"{split} ({report.get(split + '_weights', '?')} weights): overall acc {100 * m['overall_acc']:.1f}%  mean class acc "
                         f"{100 * m['mean_class_acc']:.1f}%  mIoU {100 * m['miou']:.1f}%")
    lines.append(f"best checkpoint: {report['best_checkpoint']}")
    lines.append(f"report: {output_dir / 'report.json'}   tensorboard --logdir {output_dir / 'tensorboard'}")
    print("\n".join(lines))
