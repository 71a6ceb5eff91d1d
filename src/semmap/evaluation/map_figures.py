"""Figures of maps: each map from above and from an evaluation view in class colours; accuracy vs resolution."""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from semmap.classes import PALETTE, colorize  # noqa: E402
from semmap.evaluation.figures import class_legend, save_figure  # noqa: E402


def up_axis(poses: list[torch.Tensor]) -> torch.Tensor:
    """The world's up direction (3,): opposite to the cameras' mean image-down (y) axis."""
    down = torch.stack([T[:3, 1].to(torch.float64) for T in poses]).mean(dim=0)
    return -down / down.norm().clamp_min(1e-9)


def top_view(centres: torch.Tensor, labels: torch.Tensor, up: torch.Tensor, ceiling: float, bounds,
             pixels: int = 480, element_size: float = 0.0, palette: np.ndarray = PALETTE) -> np.ndarray:
    """(H,W,3) uint8 image of the highest element below `ceiling` in each cell seen from above (white: none).

    bounds = (a0, a1, b0, b1) of the plane axes; the same bounds for every map of a scene. Cells are no
    smaller than element_size (a voxel's side), so voxels fill their cells.
    """
    e1 = torch.linalg.cross(up, torch.tensor([1.0, 0, 0], dtype=torch.float64))
    if e1.norm() < 0.1:
        e1 = torch.linalg.cross(up, torch.tensor([0, 1.0, 0], dtype=torch.float64))
    e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(up, e1)
    p = centres.to(torch.float64)
    a, b, h = p @ e1, p @ e2, p @ up
    a0, a1, b0, b1 = bounds
    cell = max(max(a1 - a0, b1 - b0) / pixels, element_size)
    W, H = max(1, int(math.ceil((a1 - a0) / cell))), max(1, int(math.ceil((b1 - b0) / cell)))
    image = np.full((H * W, 3), 255, dtype=np.uint8)
    keep = (h <= ceiling) & (a >= a0) & (a < a1) & (b >= b0) & (b < b1)
    if keep.any():
        idx = keep.nonzero().squeeze(1)
        col = ((a[idx] - a0) / cell).long().clamp(0, W - 1)
        row = ((b1 - b[idx]) / cell).long().clamp(0, H - 1)
        height = ((h[idx] - h[idx].min()) * 1e4).long()
        key = (height << 32) | torch.arange(idx.numel())
        best = torch.full((H * W,), -1, dtype=torch.int64).scatter_reduce(0, row * W + col, key, reduce="amax")
        hit = best >= 0
        chosen = idx[(best[hit] & 0xFFFFFFFF)]
        image[hit.numpy()] = palette[labels[chosen].numpy()]
    return image.reshape(H, W, 3)


def scene_figures(maps: dict, frames, track, eval_indices: list[int], output_dir: Path, scene: str | None,
                  classes=None) -> dict:
    """maps_top.png (each map from above) and maps_view.png (each map rendered into one evaluation frame).

    maps: report key -> a map of the map protocol (elements() and render()); classes: their ClassSet (names and
    colours; None = ScanNet's 20).
    """
    from semmap.class_sets import SCANNET20

    classes = SCANNET20 if classes is None else classes
    palette = classes.palette
    suffix = f"_{scene}" if scene else ""
    poses = [T for T in track.T_wc if T is not None]
    up = up_axis(poses)
    elements = {k: m.elements() for k, m in maps.items()}
    cam = torch.stack([T[:3, 3].to(torch.float64) for T in poses])
    ceiling = float((cam @ up).max()) + 0.1
    everything = torch.cat([e.positions.to(torch.float64) for e in elements.values() if len(e)]
                           or [cam])
    e1 = torch.linalg.cross(up, torch.tensor([1.0, 0, 0], dtype=torch.float64))
    if e1.norm() < 0.1:
        e1 = torch.linalg.cross(up, torch.tensor([0, 1.0, 0], dtype=torch.float64))
    e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(up, e1)
    a, b = everything @ e1, everything @ e2
    bounds = (float(torch.quantile(a.float(), 0.005)), float(torch.quantile(a.float(), 0.995)) + 1e-3,
              float(torch.quantile(b.float(), 0.005)), float(torch.quantile(b.float(), 0.995)) + 1e-3)
    n = len(maps)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows + 0.6), squeeze=False)
    present: set[int] = set()
    for ax, (key, e) in zip(axes.flat, elements.items()):
        ax.imshow(top_view(e.positions, e.labels, up, ceiling, bounds, element_size=e.size, palette=palette),
                  extent=(0, 1, 0, 1), interpolation="nearest")
        ax.set_title(key, fontsize=9)
        present |= set(torch.unique(e.labels).tolist())
    for ax in axes.flat:
        ax.axis("off")
    class_legend(fig, sorted(c for c in present if c), classes.names, palette)
    fig.suptitle("maps from above (class colours; elements below the highest camera)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    top = save_figure(fig, output_dir / f"maps_top{suffix}.png").name
    out = {"maps_top": top}
    if eval_indices:
        i = eval_indices[len(eval_indices) // 2]
        frame = frames[i]
        T = track.T_wc[i]
        panels = [("colour", (frame.rgb.permute(1, 2, 0).clamp(0, 1).numpy() * 255).astype(np.uint8))]
        if frame.label is not None:
            panels.append(("ground truth", colorize(frame.label, palette)))
        for key, m in maps.items():
            rendered = m.render(frame.K, T, frame.height, frame.width, probabilities=False)
            panels.append((key, colorize(rendered.labels, palette)))
        cols = min(4, len(panels))
        rows = math.ceil(len(panels) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows + 0.6), squeeze=False)
        for ax, (title, image) in zip(axes.flat, panels):
            ax.imshow(image)
            ax.set_title(title, fontsize=9)
        for ax in axes.flat:
            ax.axis("off")
        class_legend(fig, sorted(c for c in present if c), classes.names, palette)
        fig.suptitle(f"maps rendered into frame {frame.scene}/{frame.frame_id} (black: nothing)", fontsize=10)
        fig.tight_layout(rect=(0, 0.06, 1, 0.97))
        out["maps_view"] = save_figure(fig, output_dir / f"maps_view{suffix}.png").name
    return out


def voxel_maps_by_resolution(methods: dict) -> dict[str, dict[float, dict]]:
    """Report keys `<name>_<resolution>` (bayes_0.02, bayes_f16_0.04, ...) grouped: name -> {resolution: entry}."""
    out: dict[str, dict[float, dict]] = {}
    for key, value in methods.items():
        match = re.fullmatch(r"(.+)_(\d+(?:\.\d*)?(?:e-?\d+)?)", key)
        if match:
            out.setdefault(match.group(1), {})[float(match.group(2))] = value
    return out


def resolution_plot(report: dict, path: Path) -> str:
    """Overall accuracy and mIoU of the voxel maps against resolution, single-view as a reference line."""
    methods = report["methods"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, metric, title in ((axes[0], "overall_acc", "overall accuracy"), (axes[1], "miou", "mIoU")):
        for i, (fusion, by_size) in enumerate(voxel_maps_by_resolution(methods).items()):
            marker, colour = "os^vD"[i % 5], f"C{(0, 3, 2, 4, 5)[i % 5]}"
            pts = sorted(by_size.items())
            res = [p[0] for p in pts]
            ax.plot(res, [100 * nan_none(p[1][metric]) for p in pts], marker=marker, color=colour,
                    label=f"{fusion} (inference frames)")
            ax.plot(res, [100 * nan_none(p[1]["heldout"][metric]) for p in pts], marker=marker, color=colour,
                    linestyle="--", label=f"{fusion} (held-out frames)")
        if "single_view" in methods:
            ax.axhline(100 * nan_none(methods["single_view"][metric]), color="grey", linestyle=":",
                       label="single_view (inference frames)")
        ax.set_ylabel("%")
        ax.set_xlabel("voxel size (m)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path).name


def nan_none(value):
    return math.nan if value is None else value
