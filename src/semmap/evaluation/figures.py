"""Figures people look at: contact sheets of frames, later map renders and plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from semmap.classes import CLASS_NAMES, PALETTE, colorize  # noqa: E402
from semmap.types import RGBDFrame  # noqa: E402
from semmap.utils.io import atomic_path  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def class_legend(fig, classes, names=CLASS_NAMES, palette=PALETTE) -> None:
    handles = [Patch(color=palette[c] / 255.0, label=names[c]) for c in classes]
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)


def contact_sheet(frames: list[RGBDFrame], path: str | Path, max_depth: float | None = None, names=CLASS_NAMES,
                  palette=PALETTE) -> Path:
    """One row per frame: colour, depth (0 = no reading, black), labels in the class colours."""
    has_labels = any(f.label is not None for f in frames)
    cols = 3 if has_labels else 2
    fig, axes = plt.subplots(len(frames), cols, figsize=(3.2 * cols, 2.5 * len(frames) + 0.6), squeeze=False)
    vmax = max_depth or max(float(f.depth.max()) for f in frames) or 1.0
    present: set[int] = set()
    for row, frame in zip(axes, frames):
        row[0].imshow(frame.rgb.permute(1, 2, 0).numpy())
        row[0].set_title(f"{frame.scene} / {frame.frame_id}", fontsize=8)
        depth = np.ma.masked_equal(frame.depth[0].numpy(), 0)
        cmap = plt.get_cmap("turbo").copy()
        cmap.set_bad("black")
        im = row[1].imshow(depth, cmap=cmap, vmin=0, vmax=vmax)
        fig.colorbar(im, ax=row[1], fraction=0.035, pad=0.02, label="m")
        if has_labels:
            if frame.label is not None:
                row[2].imshow(colorize(frame.label, palette))
                present |= set(frame.label.unique().tolist())
            else:
                row[2].text(0.5, 0.5, "no labels", ha="center", va="center")
        for ax in row:
            ax.axis("off")
    for ax, title in zip(axes[0], ("colour", "depth", "labels")):
        ax.set_title(ax.get_title() + ("\n" if ax.get_title() else "") + title, fontsize=9)
    class_legend(fig, sorted(present), names, palette)
    fig.tight_layout(rect=(0, 0.05 if has_labels else 0, 1, 1))
    return save_figure(fig, path)


def confusion_figure(cm: np.ndarray, path: str | Path, names=CLASS_NAMES, title: str = "") -> Path:
    """Row-normalised confusion matrix (rows: true class, columns: predicted) over the classes that occur in either;
    each row reads as where that class's pixels went (the diagonal is its accuracy)."""
    cm = np.asarray(cm, dtype=np.float64)
    present = [k for k in range(1, len(cm)) if cm[k].sum() > 0 or cm[:, k].sum() > 0]
    sub = cm[np.ix_(present, present)]
    rows = sub.sum(1, keepdims=True)
    norm = np.divide(sub, rows, out=np.zeros_like(sub), where=rows > 0)
    n = len(present)
    fig, ax = plt.subplots(figsize=(1.2 + 0.42 * n, 1.0 + 0.4 * n))
    im = ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
    labels = [names[k] for k in present]
    ax.set_xticks(range(n), labels, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), labels, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true (row-normalised)")
    for i in range(n):
        for j in range(n):
            if norm[i, j] >= 0.005:
                ax.text(j, i, f"{100 * norm[i, j]:.0f}", ha="center", va="center", fontsize=6,
                        color="white" if norm[i, j] > 0.6 else "black")
    fig.colorbar(im, ax=ax, fraction=0.04)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figure(fig, path)
