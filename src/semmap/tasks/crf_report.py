"""What task=segmentation reports about the CRF: pre/post blocks, the paper's Table 1 shape, a Fig. 1-like figure."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from torch import Tensor

from semmap.class_sets import mapped_ids
from semmap.classes import CLASS_NAMES, PALETTE
from semmap.evaluation.overlays import segmentation_examples
from semmap.evaluation.report import pct
from semmap.evaluation.segmentation import summary_block
from semmap.refine.upsample import labels

BLOCK_KEYS = ("overall_acc", "mean_class_acc", "miou", "class_acc", "class_iou")


def crf_blocks(network: Tensor, refined: Tensor, names=CLASS_NAMES) -> dict:
    """{'pre_crf': ..., 'post_crf': ...} from the confusion matrices of the network's and the refined labels."""
    return {name: {k: v for k, v in summary_block(cm, names).items() if k in BLOCK_KEYS}
            for name, cm in (("pre_crf", network), ("post_crf", refined))}


def table1(columns: list[tuple[str, dict]]) -> tuple[list[str], list[list[str]]]:
    """The shape of the paper's Table 1: rows Pre-CRF / Post-CRF, one column per (model, split) report with
    'overall / per-class' accuracy in %. columns: [(title, report with pre_crf and post_crf blocks)]."""
    headers = ["Overall / per-class accuracy (%)", *(title for title, _ in columns)]
    rows = [[label, *(f"{pct(r[key]['overall_acc'])} / {pct(r[key]['mean_class_acc'])}" for _, r in columns)]
            for label, key in (("Pre-CRF", "pre_crf"), ("Post-CRF", "post_crf"))]
    return headers, rows


def crf_examples_figure(examples: list[dict], refiners: dict[str, Callable], path: str | Path, names=CLASS_NAMES,
                        palette=PALETTE, lut: Tensor | None = None) -> Path:
    """Like the paper's Fig. 1: frame, ground truth, pre-CRF, then the CRF-processed labels of each refiner.

    examples: [{'title', 'rgb' (H,W,3) uint8, 'label' (H,W), 'probs' (C,H,W)}]; refiners: {'CRF I=3': refine, ...};
    lut (C,): the network's class ids to the data's (names, palette), when they differ.
    """
    rows = []
    for ex in examples:
        preds = {"pre-CRF": mapped_ids(labels(ex["probs"]), lut).numpy()}
        for name, refine in refiners.items():
            preds[name] = mapped_ids(labels(refine(ex["probs"], ex["rgb"])), lut).numpy()
        rows.append({"title": ex["title"], "rgb": ex["rgb"], "label": ex["label"], "preds": preds})
    return segmentation_examples(rows, path, names, palette)
