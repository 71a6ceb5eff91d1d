"""Random hyperparameter search as a Hydra multirun: the sampling resolver and the end-of-sweep summary.

configs/hparams_search/random_lr_wd.yaml runs trials search.trial=0..9; each trial's learning rate and L2
weight are drawn log-uniformly by ${semmap.loguniform:[low,high],seed,trial,name}, reproducibly from
(seed, trial, name). SearchSummary (a Hydra callback) writes search_summary.{json,md,png} into the sweep folder.
"""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path

import numpy as np
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from semmap.evaluation.figures import plt, save_figure
from semmap.evaluation.report import markdown_table
from semmap.tasks.runner import FAILED
from semmap.utils.io import write_json_atomic, write_text_atomic


def loguniform(bounds, seed, trial, name: str) -> float:
    """A log-uniform sample in [low, high], the same for the same (seed, trial, name)."""
    low, high = (float(v) for v in bounds)
    if not 0 < low <= high:
        raise ValueError(f"log-uniform bounds must be 0 < low <= high, got {list(bounds)}")
    rng = np.random.default_rng([int(seed), int(trial), zlib.crc32(str(name).encode())])
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def register_resolvers() -> None:
    from semmap.class_sets import num_classes_of

    OmegaConf.register_new_resolver("semmap.loguniform", loguniform, replace=True)
    OmegaConf.register_new_resolver("semmap.num_classes", num_classes_of, replace=True)


def read_trials(sweep_dir: Path, metric: str) -> list[dict]:
    """One row per finished job folder (with report.json): trial, lr, weight_decay, the metric, folder."""
    trials = []
    for job in sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name)):
        report_path, config_path = job / "report.json", job / "config.yaml"
        if (job / FAILED).is_file():
            trials.append({"job": int(job.name), "status": "failed: " + (job / FAILED).read_text().strip()})
            continue
        if not report_path.is_file() or not config_path.is_file():
            trials.append({"job": int(job.name), "status": "no report (failed or unfinished)"})
            continue
        report, config = json.loads(report_path.read_text()), OmegaConf.load(config_path)
        trials.append({"job": int(job.name), "trial": OmegaConf.select(config, "search.trial"),
                       "lr": OmegaConf.select(config, "optimizer.lr"),
                       "weight_decay": OmegaConf.select(config, "optimizer.weight_decay"),
                       metric: report.get(metric), "best_checkpoint": report.get("best_checkpoint"),
                       "status": "done"})
    return trials


def summarize(sweep_dir: Path, metric: str = "best_val_mean_class_acc") -> dict:
    """Write search_summary.json / .md / .png into sweep_dir; the best trial by `metric` (higher is better)."""
    trials = read_trials(sweep_dir, metric)
    scored = [t for t in trials if isinstance(t.get(metric), (int, float))]
    best = max(scored, key=lambda t: t[metric]) if scored else None
    summary = {"metric": metric, "trials": trials, "best": best,
               "best_overrides": None if best is None else
               f"optimizer.lr={best['lr']:.6g} optimizer.weight_decay={best['weight_decay']:.6g}"}
    write_json_atomic(sweep_dir / "search_summary.json", summary)
    rows = [[t["job"], "-" if t.get("trial") is None else t["trial"], f"{t['lr']:.3g}" if t.get("lr") else "-",
             f"{t['weight_decay']:.3g}" if t.get("weight_decay") else "-",
             f"{100 * t[metric]:.2f}" if isinstance(t.get(metric), (int, float)) else t["status"],
             "best" if t is best else ""] for t in trials]
    md = ["# Hyperparameter search", "", f"{len(trials)} trial(s); score: {metric} (%).", "",
          markdown_table(["job", "trial", "learning rate", "L2 weight", "score", ""], rows), ""]
    if best:
        md += [f"Best: job {best['job']}, learning rate {best['lr']:.4g}, L2 weight {best['weight_decay']:.4g}, "
               f"{metric} {100 * best[metric]:.2f}%.", "", f"Reuse it: `python train.py {summary['best_overrides']}`", ""]
        fig, ax = plt.subplots(figsize=(5, 4))
        points = ax.scatter([t["lr"] for t in scored], [t["weight_decay"] for t in scored],
                            c=[100 * t[metric] for t in scored], cmap="viridis", s=60)
        ax.scatter([best["lr"]], [best["weight_decay"]], s=200, facecolors="none", edgecolors="red")
        ax.set(xscale="log", yscale="log", xlabel="learning rate", ylabel="L2 weight (weight decay)")
        fig.colorbar(points, label=f"{metric} (%)")
        fig.tight_layout()
        save_figure(fig, sweep_dir / "search_summary.png")
        md += ["![trials](search_summary.png)", ""]
    write_text_atomic(sweep_dir / "search_summary.md", "\n".join(md))
    print("\n".join(md))
    return summary


class SearchSummary(Callback):
    """Hydra callback: after the multirun, summarise every trial of the sweep folder."""

    def __init__(self, metric: str = "best_val_mean_class_acc"):
        self.metric = metric

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        summarize(Path(config.hydra.sweep.dir), self.metric)
