"""task=segmentation: a trained segmenter on labelled frames -> report.json, report.md, report.html, examples.png.

The frame loop `evaluate_frames` is the seam for refinement: given `refine(probs (21,H,W), rgb uint8 (H,W,3))
-> probs`, it scores the network's upsampled output and the refined output side by side.
"""

from __future__ import annotations

import logging
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch import Tensor, nn

from semmap.class_sets import configured_class_set, mapped_ids, mapping
from semmap.classes import CLASS_NAMES, NUM_CLASSES
from semmap.data.base import RGBDDataset
from semmap.errors import ConfigError, DataError, SemmapError
from semmap.evaluation.figures import confusion_figure
from semmap.evaluation.overlays import segmentation_examples, to_uint8
from semmap.evaluation.report import html_figure, html_page, html_paragraph, html_table, markdown_table, num, pct
from semmap.evaluation.segmentation import confusion_matrix, summary_block
from semmap.labels.segmenter import frame_source, segment
from semmap.models.checkpoint import checkpoint_classes, load_segmenter
from semmap.refine import FastDenseCRF, PyDenseCRF
from semmap.tasks.crf_report import crf_blocks, crf_examples_figure, table1
from semmap.tasks.splits import split_dataset
from semmap.utils.io import write_json_atomic, write_text_atomic
from semmap.utils.probabilities import predicted_labels

log = logging.getLogger(__name__)

Refine = Callable[[Tensor, "object"], Tensor]  # (probs (21,H,W), rgb uint8 (H,W,3)) -> probs (21,H,W)


@dataclass
class FrameEvaluation:
    """What evaluate_frames measured. confusion: the network's (upsampled) labels; refined: after `refine`."""

    confusion: Tensor
    refined: Tensor | None = None
    frames: int = 0
    ms_net: list[float] = field(default_factory=list)
    ms_refine: list[float] = field(default_factory=list)
    examples: list[dict] = field(default_factory=list)

    @property
    def ms_per_frame(self) -> float | None:
        """Median network time per frame (the first frame, a warm-up, is left out when there are others).

        The median, not the mean: on a CPU shared with other jobs a few frames can take many times longer.
        """
        times = self.ms_net[1:] or self.ms_net
        return float(statistics.median(times)) if times else None

    @property
    def refine_ms_per_frame(self) -> float | None:
        return sum(self.ms_refine) / len(self.ms_refine) if self.ms_refine else None


def evaluate_frames(net: nn.Module, dataset: RGBDDataset, *, max_depth: float, refine: Refine | None = None,
                    device: str | torch.device = "cpu", examples: int = 0, progress: bool = True,
                    num_classes: int = NUM_CLASSES, lut: Tensor | None = None) -> FrameEvaluation:
    """Run the network on every labelled frame; accumulate confusion matrices before and after `refine`.

    For each frame (semmap.labels.segmenter.segment): rgbd = normalize_rgbd(rgb, depth, max_depth); logits =
    predict_logits (bilinear to the frame); probs = softmax; labels = argmax over 1..20 (predicted_labels). With
    `refine`, probs_refined = refine(probs on CPU, rgb uint8) are scored too. `examples` frames, evenly spaced,
    are kept for figures. The data's labels are ids 0..num_classes-1; lut maps the network's class ids onto them
    when the checkpoint predicts another class set (semmap.class_sets.mapping).
    """
    n = len(dataset)
    k = int(num_classes)
    result = FrameEvaluation(torch.zeros(k, k, dtype=torch.int64), torch.zeros(k, k, dtype=torch.int64) if refine else None)
    keep = {round(i * (n - 1) / max(examples - 1, 1)) for i in range(examples)} if examples and n else set()
    for segmented in segment(net, dataset, max_depth=max_depth, device=device, progress=progress):
        i, frame, probs = segmented.index, segmented.frame, segmented.probs
        if frame.label is None:
            raise DataError(frame_source(dataset, i), "has no labels: task=segmentation needs labelled frames")
        if int(frame.label.max()) >= k:
            raise DataError(frame_source(dataset, i), f"label value {int(frame.label.max())} is not a class id of "
                                                      f"the class set (0..{k - 1}): choose the data's classes=")
        result.ms_net.append(segmented.ms)
        pred = mapped_ids(predicted_labels(probs, dim=0), lut)
        result.confusion += confusion_matrix(pred, frame.label, k)
        preds = {"network": pred}
        if refine is not None:
            rgb8 = to_uint8(frame.rgb)
            start = time.perf_counter()
            try:
                refined = refine(probs, rgb8)
            except SemmapError as error:  # say which frame (NaN logits never get here: segment blames the checkpoint)
                raise SemmapError(f"{frame_source(dataset, i)}: {error}") from None
            result.ms_refine.append(1000 * (time.perf_counter() - start))
            preds["refined"] = mapped_ids(predicted_labels(refined, dim=0), lut)
            result.refined += confusion_matrix(preds["refined"], frame.label, k)
        if i in keep:
            result.examples.append({"title": f"{frame.scene} / {frame.frame_id}", "rgb": to_uint8(frame.rgb),
                                    "label": frame.label.numpy(), "preds": {k: v.numpy() for k, v in preds.items()}})
            if refine is not None:  # for the CRF figure (crf_report.crf_examples_figure)
                result.examples[-1]["probs"] = probs
        result.frames += 1
    return result


def model_size(net: nn.Module) -> tuple[int, float]:
    """(parameter count, MB of parameters and buffers) of what inference runs: an auxiliary head is left out."""
    tensors = {name: t for name, t in [*net.named_parameters(), *net.named_buffers()]
               if not name.startswith("aux_head.")}
    params = sum(t.numel() for name, t in net.named_parameters() if name in tensors)
    nbytes = sum(t.numel() * t.element_size() for t in tensors.values())
    return params, nbytes / 2 ** 20


def select_split(dataset: RGBDDataset, meta: dict, split: str | None, path: str) -> tuple[RGBDDataset, list[str]]:
    """The frames of the checkpoint's train/val/test scenes (split), or all frames (split null, with a warning
    when the checkpoint's training scenes are among them). Errors: semmap.tasks.splits.split_scenes."""
    if split is None:
        trained_on = sorted(set((meta.get("splits") or {}).get("train", [])) & set(dataset.scenes))
        if trained_on:
            log.warning("task.split=null evaluates every frame, the checkpoint's training scenes %s included; "
                        "task.split=test evaluates its test scenes only", trained_on)
    return split_dataset(split, meta, dataset, checkpoint=path, null_hint="evaluate every frame")


def model_label(meta: dict) -> str:
    """A short readable name: 'mobilenet_rgbd w=0.5', 'pspnet_mobilenet_v2 RGB-D', ..."""
    kwargs = meta.get("kwargs") or {}
    bits = [meta.get("arch", "?")]
    if "width_mult" in kwargs:
        bits.append(f"w={kwargs['width_mult']:g}")
    bits.append("RGB-D" if meta.get("in_channels") == 4 else "RGB")
    return " ".join(bits)


def segmentation_report(evaluation: FrameEvaluation, net: nn.Module, meta: dict, names=CLASS_NAMES, **extra) -> dict:
    """report.json's content: the network's metrics and the run's facts; with a refiner (the dense CRF) also
    the pre_crf and post_crf blocks (overall_acc, mean_class_acc, miou, class_acc, class_iou); per class by the
    data's class names."""
    params, mb = model_size(net)
    report = {**extra, "arch": meta["arch"], "model": model_label(meta), **summary_block(evaluation.confusion, names),
              "frames": evaluation.frames, "ms_per_frame": evaluation.ms_per_frame, "params": params, "model_mb": mb}
    if evaluation.refined is not None:
        report.update(crf_blocks(evaluation.confusion, evaluation.refined, names))
        report["refine_ms_per_frame"] = evaluation.refine_ms_per_frame
    return report


def confusion_record(evaluation: FrameEvaluation, names=CLASS_NAMES) -> dict:
    """confusion.json: pixel counts, rows = true class, columns = predicted, class 0 (unlabelled) rows not counted;
    `refined` is the same after the refinement step (the dense CRF) when there is one."""
    record = {"classes": list(names), "rows": "true class", "columns": "predicted class",
              "network": evaluation.confusion.tolist()}
    if evaluation.refined is not None:
        record["refined"] = evaluation.refined.tolist()
    return record


def write_pages(report: dict, output_dir: Path, figure: str | None, names=CLASS_NAMES) -> None:
    headline = ["overall accuracy", "mean class accuracy", "mIoU", "frames", "ms / frame", "params", "MB"]
    values = [pct(report["overall_acc"]), pct(report["mean_class_acc"]), pct(report["miou"]), report["frames"],
              num(report["ms_per_frame"]), f"{report['params'] / 1e6:.2f}M", num(report["model_mb"])]
    classes = [[name, pct(report["class_acc"][name]), pct(report["class_iou"][name])]
               for name in names[1:] if report["class_acc"].get(name) is not None
               or report["class_iou"].get(name) is not None]
    title = f"Segmentation: {report['model']} on {report.get('data', '?')}"
    what = (f"checkpoint {report.get('checkpoint')}; {report['frames']} frames of "
            f"{', '.join(report.get('scenes', [])) or 'the dataset'}; accuracies in %.")
    md = [f"# {title}", "", what, "", markdown_table(headline, [values]), "", "## Per class", "",
          markdown_table(["class", "accuracy", "IoU"], classes)]
    blocks = [html_paragraph(what), html_table(headline, [values], "Summary"),
              html_table(["class", "accuracy", "IoU"], classes, "Per class")]
    if figure:
        md += ["", f"![examples]({figure})"]
        blocks.append(html_figure(figure, "colour, ground truth, prediction, overlay"))
    if report.get("confusion_figure"):
        md += ["", "## Confusion matrix", "", f"![confusion matrix]({report['confusion_figure']})",
               "", f"Pixel counts in `{report['confusion']}` (rows: true class, columns: predicted)."]
        blocks.append(html_figure(report["confusion_figure"], "confusion matrix, rows normalised"))
    if "post_crf" in report:  # the dense CRF: the paper's Table 1 shape and its Fig. 1
        split = report.get("split") or "all frames"
        headers, rows = table1([(f"{report['model']}, {split}", report)])
        md += ["", f"## Dense CRF ({report.get('crf', '')})", "", markdown_table(headers, rows)]
        blocks.append(html_table(headers, rows, f"Dense CRF ({report.get('crf', '')})"))
        if report.get("crf_examples"):
            md += ["", f"![CRF examples]({report['crf_examples']})"]
            blocks.append(html_figure(report["crf_examples"], "colour, ground truth, pre-CRF, CRF I=3, CRF I=5"))
    write_text_atomic(output_dir / "report.md", "\n".join(md) + "\n")
    write_text_atomic(output_dir / "report.html", html_page(title, blocks))


def build_refine(cfg: DictConfig) -> Refine | None:
    """The optional refinement step (task.refine: a _target_ building the callable), e.g. a dense CRF."""
    spec = cfg.task.get("refine")
    return instantiate(spec) if spec else None


def data_classes(cfg: DictConfig, meta: dict):
    """(the data's class set, lut from the checkpoint's class ids to it or None): a checkpoint of another set is
    refused in one line unless a mapping between the sets is known (nyu40 -> scannet20)."""
    classes = configured_class_set(cfg)
    lut = mapping(checkpoint_classes(meta).name, classes.name)
    return classes, lut


def run(cfg: DictConfig, output_dir: Path) -> dict:
    net, meta = load_segmenter(cfg.ckpt_path)
    classes, lut = data_classes(cfg, meta)
    dataset, scenes = select_split(instantiate(cfg.data.dataset), meta, cfg.task.get("split"), cfg.ckpt_path)
    if not dataset.has_labels:
        raise ConfigError(f"data={cfg.data.name} has no labels; task=segmentation needs a labelled dataset")
    if len(dataset) == 0:
        raise ConfigError("no frames to evaluate")
    if float(cfg.data.max_depth) != meta["max_depth"]:
        log.warning("the model was trained with depth normalised over 0..%g m; using that, not data.max_depth=%g",
                    meta["max_depth"], cfg.data.max_depth)
    torch.set_num_threads(int(cfg.task.get("threads") or torch.get_num_threads()))
    refine = build_refine(cfg)
    evaluation = evaluate_frames(net, dataset, max_depth=meta["max_depth"], refine=refine,
                                 device=cfg.get("device", "cpu"), examples=int(cfg.task.examples),
                                 num_classes=classes.num_classes, lut=lut)
    report = segmentation_report(evaluation, net, meta, classes.names, checkpoint=str(cfg.ckpt_path),
                                 data=cfg.data.name, classes=classes.name,
                                 checkpoint_classes=checkpoint_classes(meta).name,
                                 split=cfg.task.get("split"), scenes=scenes,
                                 image_size=[dataset[0].height, dataset[0].width])
    figure = None
    if evaluation.examples:
        figure = segmentation_examples(evaluation.examples, output_dir / "examples.png", classes.names,
                                       classes.palette).name
        report["examples"] = figure
    if evaluation.refined is not None and isinstance(refine, (FastDenseCRF, PyDenseCRF)):
        report["crf"] = f"{type(refine).__name__}, I={refine.iterations}"
        if evaluation.examples:
            refiners = {f"CRF I={i}": instantiate(cfg.task.refine, iterations=i) for i in (3, 5)}
            report["crf_examples"] = crf_examples_figure(evaluation.examples, refiners, output_dir / "crf_examples.png",
                                                         classes.names, classes.palette, lut).name
    write_json_atomic(output_dir / "confusion.json", confusion_record(evaluation, classes.names))
    report["confusion"] = "confusion.json"
    report["confusion_figure"] = confusion_figure(
        evaluation.confusion.numpy(), output_dir / "confusion.png", classes.names,
        title=f"{report['model']}: where each class's pixels went (%)").name
    write_json_atomic(output_dir / "report.json", report)
    write_pages(report, output_dir, figure, classes.names)
    print(f"{report['model']}: overall acc {pct(report['overall_acc'])}%  mean class acc "
          f"{pct(report['mean_class_acc'])}%  mIoU {pct(report['miou'])}%  ({report['frames']} frames, "
          f"{num(report['ms_per_frame'])} ms/frame)")
    if "post_crf" in report:
        print(markdown_table(*table1([(f"{report['model']}, {report.get('split') or 'all frames'}", report)])))
    print(f"report: {output_dir / 'report.json'}, {output_dir / 'report.html'}")
    return report
