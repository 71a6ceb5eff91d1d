"""task=crf_search: random search of the CRF parameters for the best post-CRF mean class accuracy.

As the paper (section 3.4): sample the kernel parameters crf.search.samples times and keep the setting with the
best post-CRF mean per-class accuracy on validation images, crf.search.per_scene of them per scene. Writes
trials.json, report.json, report.md, search.png and the winner as a crf config file, DIR/crf/<name>.yaml.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from hydra.utils import instantiate  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from torch import Tensor  # noqa: E402
from tqdm import tqdm  # noqa: E402

from semmap.classes import NUM_CLASSES  # noqa: E402
from semmap.data.base import RGBDDataset  # noqa: E402
from semmap.errors import ConfigError, SemmapError  # noqa: E402
from semmap.evaluation.figures import save_figure  # noqa: E402
from semmap.evaluation.report import markdown_table, pct  # noqa: E402
from semmap.evaluation.segmentation import confusion_matrix, metrics_from_confusion  # noqa: E402
from semmap.labels.segmenter import segment  # noqa: E402
from semmap.models.checkpoint import load_segmenter  # noqa: E402
from semmap.refine.checks import check_iterations  # noqa: E402
from semmap.refine.search import PARAMS, candidates, check_ranges  # noqa: E402
from semmap.refine.upsample import labels  # noqa: E402
from semmap.tasks.splits import split_dataset  # noqa: E402
from semmap.utils.io import write_json_atomic, write_text_atomic  # noqa: E402

log = logging.getLogger(__name__)

Refine = Callable[[Tensor, Tensor], Tensor]


@dataclass
class SegmentedFrame:
    """One frame's network output, kept for repeated refinement: probs (21,H,W) float16, rgb (H,W,3) uint8."""

    name: str
    probs: Tensor
    rgb: Tensor
    label: Tensor | None


def select_frames(dataset: RGBDDataset, per_scene: int | None = None, total: int | None = None) -> list[int]:
    """Indices of per_scene evenly spaced frames of each scene (all when None), then `total` evenly spaced."""
    chosen = []
    for scene in dataset.scenes:
        idx = dataset.frame_indices(scene)
        if per_scene is not None and len(idx) > per_scene:
            # the middle of per_scene equal parts of the scene
            idx = [idx[int((k + 0.5) * len(idx) / per_scene)] for k in range(per_scene)]
        chosen += idx
    if total is not None and len(chosen) > total:
        chosen = [chosen[int((k + 0.5) * len(chosen) / total)] for k in range(total)]
    return chosen


def segment_frames(net, dataset: RGBDDataset, indices: list[int], max_depth: float, device="cpu",
                   progress: bool = True, lut: Tensor | None = None,
                   num_classes: int = NUM_CLASSES) -> list[SegmentedFrame]:
    """The network's upsampled class probabilities for the chosen frames (semmap.labels.segmenter.segment), in the
    data's class set (through lut (C,) when the checkpoint's is another, to num_classes), stored as float16."""
    from semmap.labels.segmenter import mapped_probabilities

    out = []
    for segmented in segment(net, dataset, indices, max_depth=max_depth, device=device, progress=progress):
        frame = segmented.frame
        probs = segmented.probs if lut is None else mapped_probabilities(segmented.probs, lut, num_classes)
        rgb = (frame.rgb.permute(1, 2, 0) * 255).round().clamp(0, 255).to(torch.uint8).contiguous()
        out.append(SegmentedFrame(f"{frame.scene}/{frame.frame_id}", probs.half(), rgb, frame.label))
    return out


def frame_probs(frame: SegmentedFrame) -> Tensor:
    """The frame's stored probabilities (C,H,W) as float32, renormalised (undoing float16 rounding of the sums)."""
    probs = frame.probs.float()
    return probs.div_(probs.sum(0, keepdim=True))


def refined_probs(refine: Refine, frame: SegmentedFrame, probs: Tensor) -> Tensor:
    """refine(probs, frame.rgb); a refinement error names the frame."""
    try:
        return refine(probs, frame.rgb)
    except SemmapError as error:
        raise SemmapError(f"{frame.name}: {error}") from None


def refine_frame(refine: Refine, frame: SegmentedFrame) -> Tensor:
    """Refined labels (H,W) of one frame; a refinement error names the frame."""
    return labels(refined_probs(refine, frame, frame_probs(frame)))


def score(refine: Refine, frames: list[SegmentedFrame]) -> dict:
    """overall_acc, mean_class_acc, miou of the refined labels over all frames' pixels together."""
    C = frames[0].probs.shape[0] if frames else NUM_CLASSES  # the data's class set
    cm = torch.zeros(C, C, dtype=torch.int64)
    for frame in frames:
        cm += confusion_matrix(refine_frame(refine, frame), frame.label, C)
    m = metrics_from_confusion(cm)
    return {k: m[k] for k in ("overall_acc", "mean_class_acc", "miou")}


def crf_params(crf: DictConfig) -> dict[str, float]:
    """The kernel parameters of the crf config."""
    return {name: float(crf[name]) for name in PARAMS}


def random_search(make_refiner: Callable[..., Refine], frames: list[SegmentedFrame], start: dict, ranges: dict,
                  samples: int, seed: int = 0, progress: bool = True) -> list[dict]:
    """Score `start` and `samples` random parameter sets; trials in order, each {trial, params, scores, ms}."""
    trials = []
    bar = tqdm(candidates(start, check_ranges(ranges), samples, seed), desc="CRF search", unit="trial",
               disable=not progress)
    for k, params in enumerate(bar):
        began = time.perf_counter()
        scores = score(make_refiner(**params), frames)
        trials.append({"trial": k, "start": k == 0, "params": params, **scores,
                       "ms_per_frame": 1000 * (time.perf_counter() - began) / len(frames)})
        bar.set_postfix(best=f"{100 * max(t['mean_class_acc'] for t in trials):.1f}%")
    return trials


def best_trial(trials: list[dict]) -> dict:
    """The trial with the highest mean class accuracy (the earliest on ties)."""
    return max(trials, key=lambda t: (t["mean_class_acc"] if not math.isnan(t["mean_class_acc"]) else -1,
                                      -t["trial"]))


def params_file_text(params: dict, iterations: int, note: str) -> str:
    """A crf config file: the default group file with these parameters (loads with crf=<its name>)."""
    lines = [f"# {line}" for line in note.splitlines()]
    lines += ["defaults:", "  - default", "  - _self_", "", f"iterations: {int(iterations)}"]
    lines += [f"{name}: {params[name]:.6g}" for name in PARAMS]
    return "\n".join(lines) + "\n"


def search_figure(trials: list[dict], path: Path, no_crf: float | None = None) -> Path:
    """Mean class accuracy of every trial, and against each parameter (log scale); start and best marked."""
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

    best = best_trial(trials)
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.2))
    axes = axes.reshape(1, -1)
    acc = [100 * t["mean_class_acc"] for t in trials]
    ax = axes[0, 0]
    ax.plot(range(len(trials)), acc, "o", ms=3, color="tab:blue")
    ax.axhline(acc[0], color="grey", ls="--", lw=1, label="start (trial 0)")
    if no_crf is not None:
        ax.axhline(100 * no_crf, color="black", ls=":", lw=1, label="no CRF (I=0)")
    ax.plot([best["trial"]], [100 * best["mean_class_acc"]], "*", ms=12, color="tab:red", label="best")
    ax.set_xlabel("trial")
    ax.set_ylabel("post-CRF mean class accuracy (%)")
    ax.legend(fontsize=7)
    for ax, name in zip(axes[0, 1:], PARAMS):
        values = [t["params"][name] for t in trials]
        ax.plot(values, acc, "o", ms=3, color="tab:blue")
        ax.plot([best["params"][name]], [100 * best["mean_class_acc"]], "*", ms=12, color="tab:red")
        ax.plot([values[0]], [acc[0]], "s", ms=5, mfc="none", color="grey")
        if min(values) > 0 and max(values) / min(values) > 3:
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(ScalarFormatter())
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(name)
    fig.suptitle("CRF parameter search", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    search = cfg.crf.search  # ckpt_path, crf.iterations >= 1, search.name and .samples: semmap.tasks.settings
    name = str(search.name)
    iterations = check_iterations(cfg.crf.iterations)
    ranges = check_ranges(search.ranges)
    from semmap.tasks.segmentation import data_classes

    net, meta = load_segmenter(cfg.ckpt_path)
    classes, lut = data_classes(cfg, meta)  # a checkpoint of another set: mapped when a mapping is known
    dataset = instantiate(cfg.data.dataset)
    if not dataset.has_labels:
        raise ConfigError(f"data={cfg.data.name} has no labels; task=crf_search scores against ground truth")
    dataset, _ = split_dataset(cfg.task.get("split"), meta, dataset, checkpoint=cfg.ckpt_path)
    indices = select_frames(dataset, int(search.per_scene), search.get("max_frames"))
    if not indices:
        raise ConfigError("no frames to search on")
    frames = segment_frames(net, dataset, indices, meta["max_depth"], cfg.get("device", "cpu"), lut=lut,
                            num_classes=classes.num_classes)
    start = crf_params(cfg.crf)
    trials = random_search(lambda **p: instantiate(cfg.crf.refiner, **p), frames, start, ranges,
                           int(search.samples), int(search.seed))
    best = best_trial(trials)
    no_crf = score(instantiate(cfg.crf.refiner, iterations=0), frames)
    note = (f"CRF parameters found by task=crf_search: post-CRF mean class accuracy {pct(best['mean_class_acc'])}% "
            f"(start {pct(trials[0]['mean_class_acc'])}%)\n"
            f"on {len(frames)} frame(s) of data={cfg.data.name} (split {cfg.task.get('split')}), "
            f"{int(search.samples)} samples, I={iterations}, backend {cfg.crf.backend}, checkpoint {cfg.ckpt_path}.\n"
            f"Use: python evaluate.py ... 'hydra.searchpath=[file://{output_dir.resolve()}]' crf={name}")
    text = params_file_text(best["params"], iterations, note)
    params_path = write_text_atomic(output_dir / "crf" / f"{name}.yaml", text)
    copies = [str(params_path)]
    if search.get("save_to"):
        copies.append(str(write_text_atomic(Path(search.save_to), text)))
    write_json_atomic(output_dir / "trials.json", trials)
    figure = search_figure(trials, output_dir / "search.png", no_crf["mean_class_acc"])
    report = {"checkpoint": str(cfg.ckpt_path), "data": cfg.data.name, "split": cfg.task.get("split"),
              "frames": [f.name for f in frames], "iterations": iterations, "backend": str(cfg.crf.backend),
              "samples": int(search.samples), "seed": int(search.seed), "ranges": {k: list(v) for k, v in
                                                                                   search.ranges.items()},
              "no_crf": no_crf, "start": trials[0], "best": best,
              "gain_over_start": best["mean_class_acc"] - trials[0]["mean_class_acc"],
              "params_file": copies, "trials_file": "trials.json", "figure": figure.name}
    write_json_atomic(output_dir / "report.json", report)
    rows = [["no CRF (I=0)", "", *("" for _ in PARAMS), pct(no_crf["overall_acc"]), pct(no_crf["mean_class_acc"]),
             pct(no_crf["miou"])]]
    rows += [[label, t["trial"], *(f"{t['params'][p]:.3g}" for p in PARAMS), pct(t["overall_acc"]),
              pct(t["mean_class_acc"]), pct(t["miou"])] for label, t in (("start", trials[0]), ("best", best))]
    md = ["# CRF parameter search", "", note.replace("\n", " "), "",
          markdown_table(["", "trial", *PARAMS, "overall acc", "mean class acc", "mIoU"], rows), "",
          f"![search]({figure.name})"]
    write_text_atomic(output_dir / "report.md", "\n".join(md) + "\n")
    print(f"best of {len(trials)} trials: mean class acc {pct(best['mean_class_acc'])}% "
          f"(start {pct(trials[0]['mean_class_acc'])}%), " +
          ", ".join(f"{p}={best['params'][p]:.3g}" for p in PARAMS))
    print(f"parameters: {params_path}  (load with 'hydra.searchpath=[file://{output_dir.resolve()}]' crf={name})")
    return report
