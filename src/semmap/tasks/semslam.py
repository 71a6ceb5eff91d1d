"""evaluate.py task=semslam: online Sem-SLAM over one scene, frame by frame, and its report.

Writes DIR/trajectory.txt (TUM), DIR/checkpoints/last.ckpt (the field; map.semslam.ckpt_path= reads it),
DIR/mesh.ply (class colours), DIR/figures/{renders,trajectory,timeline}.png, DIR/frames.csv (what the loop did with
each frame), DIR/report.json, report.md, report.html.
A run that diverges stops with an error naming the frame; the checkpoint of its last good mapping and the
trajectory up to the frame before are kept.
"""

from __future__ import annotations

import logging
import resource
from dataclasses import asdict
from pathlib import Path

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from semmap.classes import PALETTE
from semmap.evaluation.figures import save_figure
from semmap.evaluation.report import html_figure, html_page, html_paragraph, html_table, markdown_table, num, pct
from semmap.evaluation.online_plot import plot_online_timeline
from semmap.evaluation.trajectory_plot import plot_trajectory_comparison
from semmap.formats.trajectory import write_tum
from semmap.lit.panels import stack_rows
from semmap.lit.semslam import panel
from semmap.neural.checkpoint import save_field
from semmap.neural.mesh import extract_mesh, write_mesh_ply
from semmap.tasks.semslam_online import (ate_of, figures_of, frame_errors, frames_csv, run_online, scene_frames,
                                        scores_of, timeline_of, trajectory_of)
from semmap.utils.io import write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)
SUMMARY = (("miou", "rendered mIoU (%)", pct), ("input_miou", "input labels' mIoU (%)", pct),
           ("depth_l1", "depth L1 (cm)", lambda v: num(None if v is None else 100 * v, 2)),
           ("psnr", "PSNR (dB)", num), ("ate_rmse", "ATE RMSE (cm)", lambda v: num(None if v is None else 100 * v, 2)),
           ("tracking_failures", "tracking failures", str), ("fps", "frames/s (tracking + mapping)", lambda v: num(v, 2)),
           ("tracking_ms", "tracking ms/frame", num), ("mapping_ms_per_frame", "mapping ms/frame", num),
           ("params", "parameters", lambda v: f"{v / 1e6:.2f} M"), ("peak_memory_mb", "peak memory (MB)", num),
           ("frames", "frames", str))


def write_renders(path: Path, scores, count: int, max_depth: float, palette=PALETTE) -> Path | None:
    """Input over rendered colour, depth and semantics for the first `count` held-out frames (class colours of
    `palette`, ScanNet's by default)."""
    rows = [panel(v, labels, r, max_depth, palette) for v, labels, r in scores.renders[:count]]
    if not rows:
        return None
    import matplotlib.pyplot as plt

    image = stack_rows(rows)
    fig, ax = plt.subplots(figsize=(image.shape[1] / 80, image.shape[0] / 80))
    ax.imshow(image)
    ax.set_axis_off()
    ax.set_title("each pair of rows: input colour, depth, labels (top) over the field's rendering (bottom)")
    return save_figure(fig, path)


def markdown_report(report: dict) -> str:
    lines = [f"# Sem-SLAM on {report['scene']} ({report['data']}, labels={report['labels']}, "
             f"poses={report['poses']})", "",
             markdown_table(["figure", "value"], [[name, fmt(report.get(key))] for key, name, fmt in SUMMARY]), "",
             "Rendered semantics, depth and colour are scored on the held-out frames (every "
             f"{report['heldout_every']}th frame, tracked but never mapped), rendered at their tracked poses.", ""]
    if report["per_class_iou"]:
        lines += ["## Per-class IoU of the rendered semantics", "",
                  markdown_table(["class", "IoU (%)"], [[k, pct(v)] for k, v in report["per_class_iou"].items()]), ""]
    for name in report["files"].get("figures", []):
        lines.append(f"![{name}]({name})")
    return "\n".join(lines) + "\n"


def html_report(report: dict) -> str:
    blocks = [html_table(["figure", "value"], [[name, fmt(report.get(key))] for key, name, fmt in SUMMARY],
                         caption="Online Sem-SLAM")]
    if report["per_class_iou"]:
        blocks.append(html_table(["class", "IoU (%)"], [[k, pct(v)] for k, v in report["per_class_iou"].items()],
                                 caption="Per-class IoU of the rendered semantics (held-out frames)"))
    blocks += [html_figure(name, name) for name in report["files"].get("figures", [])]
    blocks.append(html_paragraph(f"trajectory: {report['files']['trajectory']}, field: {report['files']['checkpoint']}"))
    return html_page(f"Sem-SLAM on {report['scene']}", blocks)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    t = cfg.task
    progress = bool(t.get("progress", True))
    scene, frames, indices = scene_frames(cfg)
    label_source = instantiate(cfg.labels.source)
    if hasattr(label_source, "check"):
        label_source.check()
    ckpt = output_dir / "checkpoints" / "last.ckpt"
    meta = {"scene": scene, "data": cfg.data.name, "labels": cfg.labels.name, "poses": cfg.poses.name,
            "task": "semslam"}
    mappings = {"n": 0}

    def on_mapped(slam):
        mappings["n"] += 1
        if mappings["n"] % int(t.checkpoint_every) == 0 or mappings["n"] == 1:
            save_field(ckpt, slam.field, **meta, frames=len(slam.records))

    def on_failure(slam, stamps):
        if slam.records:
            write_tum(output_dir / "trajectory.txt", trajectory_of(slam, stamps))
            log.error("the trajectory of the %d frames before the failure is in %s%s", len(slam.records),
                      output_dir / "trajectory.txt",
                      f"; the field of the last good mapping in {ckpt}" if ckpt.exists() else "")

    outcome = run_online(cfg, frames, indices, label_source, on_mapped=on_mapped, on_failure=on_failure,
                         progress=progress, desc=f"Sem-SLAM {scene}")
    save_field(ckpt, outcome.field, **meta, frames=len(outcome.records))
    files = {"trajectory": write_tum(output_dir / "trajectory.txt", outcome.estimate).name,
             "checkpoint": str(ckpt.relative_to(output_dir)), "figures": []}
    scores = scores_of(outcome, cfg.mapper, progress)
    report = {"task": "semslam", "scene": scene, "data": cfg.data.name, "labels": cfg.labels.name,
              "poses": cfg.poses.name, "fusion": outcome.field.spec["fusion"], "image_size": list(cfg.mapper.image_size),
              "compiled": outcome.field.compiled,
              "heldout_every": int(cfg.mapper.heldout_every), **figures_of(outcome, scores)}
    comparison, why = ate_of(outcome, str(t.align))
    report["ate_rmse"] = None if comparison is None else comparison.report["ate_rmse"]
    report["ate"] = comparison.report if comparison is not None else {"evaluated": False, "why": why}
    report["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report["bounds"] = [list(outcome.bounds[0]), list(outcome.bounds[1])]
    report["weights"] = OmegaConf.to_container(cfg.mapper.weights, resolve=True)
    report["tracking"] = (asdict(outcome.slam.tracking) if outcome.slam.tracking is not None  # as resolved
                          else OmegaConf.to_container(cfg.mapper.tracking, resolve=True))
    report["mapping"] = OmegaConf.to_container(cfg.mapper.mapping, resolve=True)
    if t.get("mesh", True):
        files["mesh"] = write_mesh_ply(output_dir / "mesh.ply",
                                       extract_mesh(outcome.field, float(cfg.mapper.mesh_resolution)),
                                       outcome.classes.palette).name
    renders = write_renders(output_dir / "figures" / "renders.png", scores, int(t.figure_frames),
                            float(cfg.data.max_depth), outcome.classes.palette)
    if renders is not None:
        files["figures"].append(str(renders.relative_to(output_dir)))
    if comparison is not None:
        plot = plot_trajectory_comparison(comparison, output_dir / "figures" / "trajectory.png",
                                          title=f"Sem-SLAM ({cfg.poses.name}) on {scene}")
        files["figures"].append(str(plot.relative_to(output_dir)))
    errors = frame_errors(outcome, comparison)
    timeline = plot_online_timeline(timeline_of(outcome, errors), output_dir / "figures" / "timeline.png",
                                    title=f"Sem-SLAM ({cfg.poses.name}) on {scene}, frame by frame")
    files["figures"].append(str(timeline.relative_to(output_dir)))
    files["frames"] = write_text_atomic(output_dir / "frames.csv", frames_csv(outcome, errors)).name
    report["files"] = files
    report = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in report.items()}
    write_json_atomic(output_dir / "report.json", report)
    write_text_atomic(output_dir / "report.md", markdown_report(report))
    write_text_atomic(output_dir / "report.html", html_report(report))
    ate = "-" if report["ate_rmse"] is None else f"{100 * report['ate_rmse']:.2f} cm"
    print(f"Sem-SLAM on {scene}: {report['frames']} frames at {report['fps']:.2f} frames/s, ATE {ate}, "
          f"{report['tracking_failures']} tracking failures; held-out mIoU {pct(report['miou'])}% (input "
          f"{pct(report['input_miou'])}%), depth L1 {num(100 * report['depth_l1'], 2)} cm, PSNR {num(report['psnr'])} dB"
          f"\nreport: {output_dir / 'report.md'}")
    return report
