"""Figures of segmentation results: frame, ground truth, prediction(s) and an overlay, in the class colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from semmap.classes import CLASS_NAMES, PALETTE, colorize
from semmap.evaluation.figures import class_legend, plt, save_figure


def overlay(rgb: np.ndarray, label: np.ndarray, alpha: float = 0.5, palette: np.ndarray = PALETTE) -> np.ndarray:
    """(H,W,3) uint8 image blended with the class colours of label (H,W); unlabelled pixels stay as they are."""
    colours = colorize(label, palette).astype(np.float32)
    out = rgb.astype(np.float32)
    mask = label > 0
    out[mask] = (1 - alpha) * out[mask] + alpha * colours[mask]
    return out.round().astype(np.uint8)


def to_uint8(rgb: torch.Tensor) -> np.ndarray:
    """(3,H,W) [0,1] -> (H,W,3) uint8."""
    return (rgb.detach().cpu().permute(1, 2, 0).clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)


def segmentation_examples(rows: list[dict], path: str | Path, names=CLASS_NAMES, palette=PALETTE) -> Path:
    """One row per frame. Each row: {'title', 'rgb' (H,W,3) uint8, 'label' (H,W), 'preds': {name: (H,W)}}.

    Columns: colour, ground truth, each prediction, and the first prediction over the colour image; colours and
    legend names of the class set (names, palette (K,3)).
    """
    columns = list(rows[0]["preds"]) if rows else []
    cols = 3 + len(columns)
    fig, axes = plt.subplots(len(rows), cols, figsize=(3.0 * cols, 2.4 * len(rows) + 0.6), squeeze=False)
    present: set[int] = set()
    for ax_row, row in zip(axes, rows):
        label = np.asarray(row["label"])
        panels = [(row["rgb"], row.get("title", "")), (colorize(label, palette), "ground truth")]
        panels += [(colorize(np.asarray(p), palette), name) for name, p in row["preds"].items()]
        first = np.asarray(next(iter(row["preds"].values())))
        panels.append((overlay(row["rgb"], first, palette=palette), f"{columns[0]} overlay"))
        present |= set(np.unique(label).tolist()) | set(np.unique(first).tolist())
        for ax, (image, title) in zip(ax_row, panels):
            ax.imshow(image)
            ax.set_title(title, fontsize=8)
            ax.axis("off")
    class_legend(fig, sorted(c for c in present if c > 0), names, palette)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return save_figure(fig, path)
