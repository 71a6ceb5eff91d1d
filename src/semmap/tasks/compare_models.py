"""task=compare_models: several checkpoints on the same frames, in the shape of the PSPNet paper's table.

Pixel accuracy, mIoU, ms per image on this machine and model size in MB for each model, in one report
(report.json, report.md, report.html and comparison.png).
"""

from __future__ import annotations

from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from semmap.errors import ConfigError, DataError
from semmap.evaluation.figures import plt, save_figure
from semmap.evaluation.report import html_figure, html_page, html_paragraph, html_table, markdown_table, num, pct
from semmap.evaluation.segmentation import summary_block
from semmap.models.checkpoint import load_segmenter
from semmap.tasks.segmentation import data_classes, evaluate_frames, model_label, model_size, select_split
from semmap.utils.io import write_json_atomic, write_text_atomic

HEADERS = ["Model name", "Pixel Acc.(%)", "Mean IoU(%)", "Mean class acc.(%)", "time(ms)", "size(MB)", "params(M)"]


def comparison_figure(rows: list[dict], path: Path) -> Path:
    """mIoU against ms per image, one labelled point per model (size of the marker ~ model MB)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for row in rows:
        ax.scatter(row["ms_per_image"], 100 * row["miou"], s=30 + 4 * row["size_mb"], alpha=0.7)
        ax.annotate(f"{row['name']} ({row['size_mb']:.0f} MB)", (row["ms_per_image"], 100 * row["miou"]),
                    fontsize=8, xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("ms per image (this machine)")
    ax.set_ylabel("mean IoU (%)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def check_same_split(metas: list[dict], paths: list, split: str | None) -> None:
    """Every checkpoint must record the same scenes for `split` (the frames all models are evaluated on)."""
    if split not in ("train", "val", "test"):
        return  # null: every frame; anything else is refused by select_split
    recorded = [(meta.get("splits") or {}).get(split) for meta in metas]
    for path, scenes in zip(paths, recorded):
        if scenes is None:
            raise DataError(path, f"records no {split} split; use task.split=null to evaluate every frame")
    if any(sorted(scenes) != sorted(recorded[0]) for scenes in recorded[1:]):
        listed = "; ".join(f"{path}: {list(scenes)}" for path, scenes in zip(paths, recorded))
        raise ConfigError(f"the checkpoints were trained with different {split} scenes ({listed}): compare models "
                          f"of one split, or use task.split=null to evaluate all of them on every frame")


def run(cfg: DictConfig, output_dir: Path) -> dict:
    paths = list(cfg.ckpt_paths)  # one or more, as many as task.names: semmap.tasks.settings
    names = list(cfg.task.get("names") or [])
    models = [load_segmenter(p) for p in paths]  # fail early on a bad file
    sets = [data_classes(cfg, meta) for _, meta in models]  # ... and on one of another class set
    classes, luts = sets[0][0], [lut for _, lut in sets]
    check_same_split([meta for _, meta in models], paths, cfg.task.get("split"))
    dataset, scenes = select_split(instantiate(cfg.data.dataset), models[0][1], cfg.task.get("split"), paths[0])
    torch.set_num_threads(int(cfg.task.get("threads") or torch.get_num_threads()))
    rows = []
    for i, (path, (net, meta)) in enumerate(zip(paths, models)):
        evaluation = evaluate_frames(net, dataset, max_depth=meta["max_depth"], device=cfg.get("device", "cpu"),
                                     num_classes=classes.num_classes, lut=luts[i])
        block = summary_block(evaluation.confusion, classes.names)
        params, mb = model_size(net)
        rows.append({"name": names[i] if names else model_label(meta), "checkpoint": str(path), "arch": meta["arch"],
                     "pixel_acc": block["overall_acc"], "miou": block["miou"],
                     "mean_class_acc": block["mean_class_acc"], "ms_per_image": evaluation.ms_per_frame,
                     "size_mb": mb, "params": params, "class_iou": block["class_iou"]})
        del net
    report = {"data": cfg.data.name, "classes": classes.name, "split": cfg.task.get("split"), "scenes": scenes,
              "frames": len(dataset),
              "image_size": [dataset[0].height, dataset[0].width], "threads": torch.get_num_threads(),
              "models": rows}
    figure = comparison_figure(rows, output_dir / "comparison.png").name
    report["figure"] = figure
    table = [[r["name"], pct(r["pixel_acc"], 2), pct(r["miou"], 2), pct(r["mean_class_acc"], 2),
              num(r["ms_per_image"], 0), num(r["size_mb"], 1), f"{r['params'] / 1e6:.2f}"] for r in rows]
    what = (f"{len(dataset)} frames ({report['image_size'][1]}x{report['image_size'][0]}) of {cfg.data.name} "
            f"{', '.join(scenes)}; time = network + upsampling per image, batch 1, "
            f"{report['threads']} threads; size = parameters and buffers in float32.")
    write_json_atomic(output_dir / "report.json", report)
    write_text_atomic(output_dir / "report.md", "\n".join(
        ["# Model comparison", "", what, "", markdown_table(HEADERS, table), "", f"![comparison]({figure})", ""]))
    write_text_atomic(output_dir / "report.html", html_page("Model comparison", [
        html_paragraph(what), html_table(HEADERS, table), html_figure(figure, "mIoU against time per image")]))
    print(markdown_table(HEADERS, table))
    print(f"report: {output_dir / 'report.json'}")
    return report
