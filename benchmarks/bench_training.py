"""Accuracy reached per CPU-minute of training, for the demo recipe (experiment=mobilenet_rgbd_w05).

A short run of the demo's recipe through the shipped configs: STEPS iterations (the schedule compressed to them,
as trainer.max_steps sets it), then the last weights on the synthetic test rooms (every EVAL_EVERY-th frame, no
CRF). CPU time is that of this process and its data-loader workers (user + system), so it counts the work, not
the load from other jobs on a shared machine; wall time is given beside it. Compare `overall_acc` and
`acc_per_cpu_minute` between commits at the same STEPS: a recipe that learns faster per unit of compute raises
both. The full demo (its own step count) is `make demo`; its figures are in the README.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

STEPS = 100
EVAL_EVERY = 4
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def cpu_seconds() -> float:
    """User + system seconds of this process and of its finished children (the data-loader workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run() -> dict:
    from semmap.data.datamodule import SegmentationView
    from semmap.evaluation.segmentation import metrics_from_confusion
    from semmap.models.inference import predict_logits
    from semmap.tasks.search import register_resolvers
    from semmap.tasks.train import run as train
    from semmap.utils.probabilities import predicted_labels
    from hydra.utils import instantiate
    from torchmetrics.classification import MulticlassConfusionMatrix

    register_resolvers()
    with tempfile.TemporaryDirectory() as tmp:
        overrides = ["experiment=mobilenet_rgbd_w05", f"trainer.max_steps={STEPS}", f"trainer.val_check_interval={STEPS}",
                     "trainer.limit_val_batches=10", "task.test=false", "trainer.enable_progress_bar=false",
                     f"output_dir={tmp}"]
        with initialize_config_dir(str(CONFIGS), version_base="1.3"):
            cfg = compose("train", overrides=overrides)
        OmegaConf.resolve(cfg)
        torch.manual_seed(0)
        cpu0, wall0 = cpu_seconds(), time.perf_counter()
        report = train(cfg, Path(tmp))
        cpu, wall = cpu_seconds() - cpu0, time.perf_counter() - wall0

        from semmap.models import load_segmenter

        net, _ = load_segmenter(report["last_checkpoint"])
        dataset = instantiate(cfg.data.dataset).select_scenes(report["splits"]["test"])
        view = SegmentationView(dataset, None, cfg.data.max_depth)
        confusion = MulticlassConfusionMatrix(cfg.num_classes, ignore_index=0)
        with torch.inference_mode():
            for i in range(0, len(view), EVAL_EVERY):
                sample = view[i]
                logits = predict_logits(net, sample["rgbd"][None])
                confusion.update(predicted_labels(logits, dim=1), sample["label"][None])
        metrics = metrics_from_confusion(confusion.compute())
    overall, per_class = float(metrics["overall_acc"]), float(metrics["mean_class_acc"])
    crops = STEPS * int(cfg.datamodule.batch_size)
    result = {
        "recipe": "experiment=mobilenet_rgbd_w05", "steps": STEPS, "batch_size": int(cfg.datamodule.batch_size),
        "crop_size": list(cfg.datamodule.crop_size), "optimizer": cfg.optimizer._target_,
        "scheduler": cfg.scheduler._target_, "test_scenes": report["splits"]["test"], "eval_every": EVAL_EVERY,
        "train_wall_s": round(wall, 1), "train_cpu_s": round(cpu, 1), "crops_per_s": round(crops / wall, 2),
        "load_average": list(os.getloadavg()), "overall_acc": round(overall, 4),
        "mean_class_acc": round(per_class, 4), "miou": round(float(metrics["miou"]), 4),
        "acc_per_cpu_minute": round(overall / (cpu / 60.0), 4),
        "mean_class_acc_per_cpu_minute": round(per_class / (cpu / 60.0), 4),
    }
    result["summary"] = [
        f"demo recipe, {STEPS} steps of batch {result['batch_size']}: {wall:.0f} s wall, {cpu:.0f} CPU-s "
        f"({result['crops_per_s']} crops/s, load {result['load_average'][0]:.1f})",
        f"test rooms (every {EVAL_EVERY}th frame, no CRF): overall {100 * overall:.1f}%, per class "
        f"{100 * per_class:.1f}%, mIoU {100 * result['miou']:.1f}%",
        f"per CPU-minute of training: {100 * result['acc_per_cpu_minute']:.1f} overall-accuracy points, "
        f"{100 * result['mean_class_acc_per_cpu_minute']:.1f} per-class points",
    ]
    return result
