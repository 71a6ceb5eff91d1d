"""task=crf_table: the paper's Table 1 from several task=segmentation reports (one per model and split).

Rows Pre-CRF / Post-CRF; one column per report, grouped by model: "overall / per-class accuracy (%)".
Writes report.json (the numbers), report.md and report.html.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from semmap.errors import DataError
from semmap.evaluation.report import html_page, html_paragraph, html_table, markdown_table
from semmap.tasks.crf_report import table1
from semmap.utils.io import read_json, write_json_atomic, write_text_atomic

TABLE_KEYS = ("overall_acc", "mean_class_acc", "miou")  # what the table takes from each pre_crf / post_crf block


def read_report(path: str | Path) -> dict:
    """A task=segmentation report.json that holds pre_crf and post_crf blocks with the table's numbers."""
    path = Path(path)
    report = read_json(path, "segmentation report")
    if not isinstance(report, dict) or "pre_crf" not in report or "post_crf" not in report:
        raise DataError(path, "has no pre_crf / post_crf blocks: write it with task=segmentation and the CRF on")
    for block in ("pre_crf", "post_crf"):
        values = report[block]
        if not isinstance(values, dict):
            raise DataError(path, f"{block} is not a block of accuracies: write it with task=segmentation")
        for key in TABLE_KEYS:
            if key not in values:
                raise DataError(path, f"{block} lacks {key}: write it with task=segmentation")
            value = values[key]
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not 0 <= value <= 1):
                raise DataError(path, f"{block}.{key} must be a fraction 0..1 or null, found {value!r}")
    for key in ("model", "split", "crf", "frames"):
        if isinstance(report.get(key), (dict, list)):
            raise DataError(path, f"{key} must be a plain value, found {type(report[key]).__name__}")
    return report


def columns(reports: list[dict]) -> list[tuple[str, dict]]:
    """(title, report) per report, ordered by model (first appearance), then val before test."""
    order = {"train": 0, "val": 1, "test": 2}
    models = list(dict.fromkeys(r.get("model", "?") for r in reports))
    ranked = sorted(reports, key=lambda r: (models.index(r.get("model", "?")), order.get(r.get("split"), 3)))
    return [(f"{r.get('model', '?')}: {r.get('split') or 'all frames'} ({r.get('crf', 'CRF')})", r) for r in ranked]


def run(cfg: DictConfig, output_dir: Path) -> dict:
    paths = list(cfg.reports)  # one or more: semmap.tasks.settings
    reports = [read_report(p) for p in paths]
    cols = columns(reports)
    headers, rows = table1(cols)
    out = {"columns": [{"title": title, "model": r.get("model"), "split": r.get("split"), "frames": r.get("frames"),
                        "crf": r.get("crf"), "pre_crf": {k: r["pre_crf"].get(k) for k in TABLE_KEYS},
                        "post_crf": {k: r["post_crf"].get(k) for k in TABLE_KEYS}}
                       for title, r in cols], "reports": [str(p) for p in paths]}
    what = "Overall / per-class (mean class) accuracy in %, before and after the dense CRF, per model and split."
    write_json_atomic(output_dir / "report.json", out)
    write_text_atomic(output_dir / "report.md", "\n".join(["# Pre- and post-CRF accuracy", "", what, "",
                                                          markdown_table(headers, rows), ""]))
    write_text_atomic(output_dir / "report.html", html_page("Pre- and post-CRF accuracy",
                                                            [html_paragraph(what), html_table(headers, rows)]))
    print(markdown_table(headers, rows))
    print(f"report: {output_dir / 'report.md'}")
    return out
