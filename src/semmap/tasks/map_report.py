"""report.md and report.html of task=maps: every method side by side, the multi-view tables, the figures."""

from __future__ import annotations

from pathlib import Path

from semmap.evaluation.report import html_figure, html_page, html_paragraph, html_table, markdown_table, num, pct
from semmap.utils.io import write_text_atomic


def _mb(value) -> str:
    return "-" if value is None else f"{value / 2 ** 20:.1f}"


def method_rows(methods: dict) -> tuple[list[str], list[list]]:
    headers = ["method", "acc", "class acc", "mIoU", "coverage", "held-out acc", "held-out mIoU",
               "held-out coverage", "3D acc", "3D mIoU", "3D completeness", "points / voxels", "MB", "MB on disk",
               "ms / frame"]
    rows = []
    for key, b in methods.items():
        h = b["heldout"]
        rows.append([key, pct(b["overall_acc"]), pct(b["mean_class_acc"]), pct(b["miou"]), pct(b["coverage"]),
                     pct(h["overall_acc"]), pct(h["miou"]), pct(h["coverage"]), pct(b["acc_3d"]), pct(b["miou_3d"]),
                     pct(b["completeness_3d"]), b.get("voxels", b.get("points", b.get("elements"))), _mb(b["bytes"]),
                     _mb(b.get("bytes_disk")), num(b["ms_per_frame"], 0)])
    return headers, rows


def multiview_rows(b: dict) -> tuple[list[str], list[list], list[str], list[list]]:
    acc = lambda x: f"{pct(x['overall_acc'])} / {pct(x['mean_class_acc'])}"  # noqa: E731
    t3 = ["per pixel", "per feature", "multi-view (product)", "multi-view (mean)", "multi-view (vote)"]
    r3 = [[acc(b["per_pixel"]), acc(b["per_feature"]), acc(b["multi_view"]), acc(b["multi_view_mean"]),
           acc(b["multi_view_vote"])]]
    t4 = ["observations per point", "agreement when wrong", "KL divergence when wrong", "map points",
          "wrong points"]
    r4 = [[num(b["obs_per_point"], 2), num(b["agreement_when_wrong"], 3), num(b["kl_when_wrong"], 4),
           b["map_points"], b["wrong_points"]]]
    return t3, r3, t4, r4


def write_report(report: dict, output_dir: Path) -> None:
    p = report["parameters"]
    what = (f"data {report['data']}, scenes {', '.join(report['scenes'])}; poses {report['poses']}; labels "
            f"{report['labels']}; w={p['w']} r={p['r']} c={p['c']} s={p['s']} I={p['I']}; "
            f"{report['frames'].get('inference', 0)} inference frames, {report['frames'].get('heldout', 0)} "
            f"held-out; free space: {report['ray_casting']} ray casting. Accuracies in %: 2D on inference and on "
            "held-out frames (z-buffered renders against ground truth, over the pixels the map covers), 3D against "
            "the ground-truth labelled cloud.")
    skipped = {k: v for k, v in report["frames"].items() if k.startswith("skipped_") and v}
    headers, rows = method_rows(report["methods"])
    title = "Semantic maps side by side"
    md = [f"# {title}", "", what, ""]
    blocks = [html_paragraph(what)]
    if skipped:
        line = "Frames skipped: " + ", ".join(f"{k[len('skipped_'):]} {v}" for k, v in skipped.items())
        md += [line, ""]
        blocks.append(html_paragraph(line))
    md += [markdown_table(headers, rows), ""]
    blocks.append(html_table(headers, rows, "All methods"))
    for key, mv in report["methods"].items():  # maps that report the multi-view tables
        if "per_feature" not in mv:
            continue
        t3, r3, t4, r4 = multiview_rows(mv)
        md += [f"## {key}: multi-view map over ORB map points (overall / per-class accuracy, %)", "",
               markdown_table(t3, r3), "", markdown_table(t4, r4), ""]
        blocks += [html_table(t3, r3, "Multi-view accuracies (overall / per class, %; the seed's Table 3)"),
                   html_table(t4, r4, "Diversity of the observations of wrong map points (the seed's Table 4)")]
    for name, caption in (("maps_top", "each map from above"), ("maps_view", "each map rendered into a frame"),
                          ("accuracy_vs_resolution", "accuracy against voxel size")):
        fig = report.get("figures", {}).get(name)
        if fig:
            md += [f"![{caption}]({fig})", ""]
            blocks.append(html_figure(fig, caption))
    write_text_atomic(output_dir / "report.md", "\n".join(md) + "\n")
    write_text_atomic(output_dir / "report.html", html_page(title, blocks))
