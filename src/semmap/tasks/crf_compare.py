"""task=crf_compare: the fast CRF backend against pydensecrf on the same frames, at the same parameters.

report.json: `agreement` (per I: fraction of pixels whose refined label is the same in both backends), `ms`
(per backend and I: mean milliseconds of the backend's call per frame; `ms_median` the median), `acc_gain` (per backend and I: overall pixel accuracy minus
that at I = 0; null without labels), plus the accuracies themselves. Also report.md and compare.png.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from hydra.utils import instantiate  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from tqdm import tqdm  # noqa: E402

from semmap.errors import ConfigError  # noqa: E402
from semmap.evaluation.figures import save_figure  # noqa: E402
from semmap.evaluation.report import markdown_table, num, pct  # noqa: E402
from semmap.evaluation.segmentation import confusion_matrix, metrics_from_confusion  # noqa: E402
from semmap.models.checkpoint import load_segmenter  # noqa: E402
from semmap.refine.checks import check_iterations  # noqa: E402
from semmap.refine import labels  # noqa: E402
from semmap.tasks.crf_search import (SegmentedFrame, crf_params, frame_probs, refine_frame,  # noqa: E402
                                     refined_probs, segment_frames, select_frames)
from semmap.tasks.splits import split_dataset  # noqa: E402
from semmap.utils.io import write_json_atomic, write_text_atomic  # noqa: E402

BACKENDS = ("pydensecrf", "fast")


def compare_iterations(listed) -> list[int]:
    """task.iterations, checked, with I = 0 always in (the baseline every acc_gain is measured against)."""
    if isinstance(listed, (str, bytes)) or not isinstance(listed, Sequence):
        raise ConfigError(f"task.iterations must be a list of CRF iterations, e.g. [0,1,5], got {listed!r}")
    if not listed:
        raise ConfigError("task.iterations lists no CRF iterations to compare")
    return sorted({0, *(check_iterations(I) for I in listed)})


def compare(refiners: dict[str, dict[int, object]], frames: list[SegmentedFrame], progress: bool = True) -> dict:
    """Run every backend at every I on every frame. refiners: {backend: {I: refine}} -> the report's figures."""
    iterations = sorted(next(iter(refiners.values())))
    if 0 not in iterations:
        raise ValueError(f"compare needs refiners at I = 0, the baseline of acc_gain; got I = {iterations}")
    same = {I: 0 for I in iterations}
    pixels = 0
    ms = {b: {I: [] for I in iterations} for b in refiners}
    C = frames[0].probs.shape[0]  # the data's class set
    cms = {b: {I: torch.zeros(C, C, dtype=torch.int64) for I in iterations} for b in refiners}
    for b in refiners:  # warm-up (the fast backend builds its spatial kernel once per image size)
        refine_frame(refiners[b][iterations[-1]], frames[0])
    for frame in tqdm(frames, desc="comparing CRF backends", unit="frame", disable=not progress):
        pixels += frame.rgb.shape[0] * frame.rgb.shape[1]
        for I in iterations:
            out = {}
            for b, by_i in refiners.items():
                probs = frame_probs(frame)
                began = time.perf_counter()  # the backend's call alone
                refined = refined_probs(by_i[I], frame, probs)
                ms[b][I].append(1000 * (time.perf_counter() - began))
                out[b] = labels(refined)
                if frame.label is not None:
                    cms[b][I] += confusion_matrix(out[b], frame.label, C)
            first, *rest = out.values()
            same[I] += int(sum((first == other).sum() for other in rest)) if rest else first.numel()
    labelled = any(f.label is not None for f in frames)
    metrics = {b: {I: metrics_from_confusion(cms[b][I]) for I in iterations} for b in refiners}
    base = 0
    key = lambda I: str(I)  # noqa: E731 - JSON object keys are strings
    report = {
        "iterations": iterations,
        "agreement": {key(I): same[I] / pixels for I in iterations},
        "ms": {b: {key(I): sum(v) / len(v) for I, v in ms[b].items()} for b in refiners},
        "ms_median": {b: {key(I): statistics.median(v) for I, v in ms[b].items()} for b in refiners},
        "acc_gain": {b: {key(I): (metrics[b][I]["overall_acc"] - metrics[b][base]["overall_acc"]) if labelled
                         else None for I in iterations} for b in refiners},
        "mean_class_acc_gain": {b: {key(I): (metrics[b][I]["mean_class_acc"] - metrics[b][base]["mean_class_acc"])
                                    if labelled else None for I in iterations} for b in refiners},
        "overall_acc": {b: {key(I): metrics[b][I]["overall_acc"] if labelled else None for I in iterations}
                        for b in refiners},
        "mean_class_acc": {b: {key(I): metrics[b][I]["mean_class_acc"] if labelled else None for I in iterations}
                           for b in refiners},
    }
    return report


def compare_figure(report: dict, path: Path) -> Path:
    """Milliseconds per frame against I for both backends; accuracy against I where there are labels."""
    its = report["iterations"]
    labelled = any(v is not None for b in report["overall_acc"].values() for v in b.values())
    fig, axes = plt.subplots(1, 3 if labelled else 2, figsize=(4.2 * (3 if labelled else 2), 3.2), squeeze=False)
    ax = axes[0, 0]
    for b, by_i in report["ms"].items():
        ax.plot(its, [by_i[str(I)] for I in its], "o-", label=b)
    ax.set_xlabel("CRF iterations I")
    ax.set_ylabel("ms per frame")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(its, [100 * report["agreement"][str(I)] for I in its], "o-", color="tab:green")
    ax.axhline(97, color="grey", ls="--", lw=1)
    ax.set_xlabel("CRF iterations I")
    ax.set_ylabel("same refined label (% of pixels)")
    if labelled:
        ax = axes[0, 2]
        for b, by_i in report["overall_acc"].items():
            ax.plot(its, [100 * by_i[str(I)] for I in its], "o-", label=f"{b} overall")
        for b, by_i in report["mean_class_acc"].items():
            ax.plot(its, [100 * by_i[str(I)] for I in its], "s--", label=f"{b} per class")
        ax.set_xlabel("CRF iterations I")
        ax.set_ylabel("accuracy (%)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    iterations = compare_iterations(cfg.task.iterations)
    from semmap.tasks.segmentation import data_classes

    net, meta = load_segmenter(cfg.ckpt_path)
    classes, lut = data_classes(cfg, meta)  # a checkpoint of another set: mapped when a mapping is known
    dataset, _ = split_dataset(cfg.task.get("split"), meta, instantiate(cfg.data.dataset), checkpoint=cfg.ckpt_path)
    indices = select_frames(dataset, None, int(cfg.task.frames))
    if not indices:
        raise ConfigError("no frames to compare on")
    frames = segment_frames(net, dataset, indices, meta["max_depth"], cfg.get("device", "cpu"), lut=lut,
                            num_classes=classes.num_classes)
    refiners = {b: {I: instantiate(cfg.crf[b], iterations=I) for I in iterations} for b in BACKENDS}
    report = {"checkpoint": str(cfg.ckpt_path), "data": cfg.data.name, "split": cfg.task.get("split"),
              "frames": [f.name for f in frames], "image_size": list(frames[0].rgb.shape[:2]),
              "params": crf_params(cfg.crf), "threads": torch.get_num_threads(),
              "device": str(refiners["fast"][iterations[0]].device), **compare(refiners, frames)}
    report["figure"] = compare_figure(report, output_dir / "compare.png").name
    write_json_atomic(output_dir / "report.json", report)
    rows = []
    for I in iterations:
        k = str(I)
        rows.append([I, pct(report["agreement"][k], 2), num(report["ms"]["pydensecrf"][k]),
                     num(report["ms"]["fast"][k]),
                     pct(report["acc_gain"]["pydensecrf"][k], 2), pct(report["acc_gain"]["fast"][k], 2)])
    headers = ["I", "agreement %", "pydensecrf ms", "fast ms", "pydensecrf gain (points)", "fast gain (points)"]
    md = ["# CRF backends: fast against pydensecrf", "",
          f"{len(frames)} frame(s) of data={cfg.data.name}, {report['image_size'][1]}x{report['image_size'][0]}, "
          f"checkpoint {cfg.ckpt_path}; parameters " + ", ".join(f"{k}={v:g}" for k, v in report["params"].items()),
          "", markdown_table(headers, rows), "", f"![compare]({report['figure']})"]
    write_text_atomic(output_dir / "report.md", "\n".join(md) + "\n")
    print(markdown_table(headers, rows))
    print(f"report: {output_dir / 'report.json'}")
    return report
