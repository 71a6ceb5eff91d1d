"""task=inspect: what a dataset holds, as report.json, a printed summary and a contact sheet."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from semmap.class_sets import class_set, configured_class_set
from semmap.data.inspect import sample_indices, summarize
from semmap.evaluation.figures import contact_sheet
from semmap.utils.io import write_json_atomic


def format_summary(report: dict) -> str:
    """The report as a few readable lines, with a text histogram of class pixels."""
    depth = report["depth_m"]
    lines = [f"dataset {report['dataset']}: {report['scenes']} scene(s), {report['frames']} usable frame(s), "
             f"image {report['image_size'][0]}x{report['image_size'][1]}"]
    if report["skipped"]:
        lines.append("skipped: " + ", ".join(f"{k} {v}" for k, v in report["skipped"].items()))
    if depth["median"] is not None:
        lines.append(f"depth (m): min {depth['min']:.3f}  median {depth['median']:.3f}  max {depth['max']:.3f}  "
                     f"valid {100 * depth['valid_fraction']:.1f}% of pixels")
    total = sum(report["class_pixels"].values())
    if report["labelled_frames"] and total:
        lines.append(f"class pixels ({report['labelled_frames']} labelled frame(s)):")
        top = max(report["class_pixels"].values())
        for name, count in report["class_pixels"].items():
            bar = "#" * round(40 * count / top) if top else ""
            lines.append(f"  {name:>15s} {100 * count / total:6.2f}%  {bar}")
    if report.get("pixels_outside_class_set"):
        lines.append(f"{report['pixels_outside_class_set']} labelled pixels hold ids outside the class set "
                     f"{report.get('classes')} (not counted above)")
    return "\n".join(lines)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    dataset = instantiate(cfg.data.dataset)
    classes = configured_class_set(cfg)  # the histogram is in the data's own class set (ADE20K's for data=ade20k)
    if getattr(dataset, "classes", classes.kind) != classes.kind:
        classes = class_set(dataset.classes)
    # progress null: a progress bar where stderr is a terminal
    report = {**summarize(dataset, cfg.task.get("progress"), classes.names), "classes": classes.name}
    frames = [dataset[i] for i in sample_indices(len(dataset), int(cfg.task.sheet_frames))]
    if frames:
        sheet = contact_sheet(frames, output_dir / "contact_sheet.png", names=classes.names, palette=classes.palette)
        report["contact_sheet"] = sheet.name
    write_json_atomic(output_dir / "report.json", report)
    print(format_summary(report))
    print(f"report: {output_dir / 'report.json'}")
    return report
