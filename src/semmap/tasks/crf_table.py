"""task=crf_table: the paper's Table 1 from several task=segmentation reports (one per model and split).

Rows Pre-CRF / Post-CRF; one column per report, grouped by model: "overall / per-class accuracy (%)".
Writes report.json (the numbers), report.md and report.html.
"""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig

from semmap.errors import ConfigError, DataError
from semmap.evaluation.report import html_page, html_paragraph, html_table, markdown_table
from semmap.tasks.crf_report import table1
from semmap.utils.io import require_file, write_json_atomic, write_text_atomic


def read_report(path: str | Path) -> dict:
    """A task=segmentation report.json that holds pre_crf and post_crf blocks."""
    path = require_file(path, "segmentation report")
    try:
        report = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DataError(path, f"is not JSON ({error})") from None
    if not isinstance(report, dict) or "pre_crf" not in report or "post_crf" not in report:
        raise DataError(path, "has no pre_crf / post_crf blocks: write it with task=segmentation and the CRF on")
    return report


def columns(reports: list[dict]) -> list[tuple[str, dict]]:
    """(title, report) per report, ordered by model (first appearance), then val before test."""
    order = {"train": 0, "val": 1, "test": 2}
    models = list(dict.fromkeys(r.get("model", "?") for r in reports))
    ranked = sorted(reports, key=lambda r: (models.index(r.get("model", "?")), order.get(r.get("split"), 3)))
    return [(f"{r.get('model', '?')}: {r.get('split') or 'all frames'} ({r.get('crf', 'CRF')})", r) for r in ranked]


def run(cfg: DictConfig, output_dir: Path) -> dict:
    paths = list(cfg.get("reports") or [])
    if not paths:
        raise ConfigError("reports must list task=segmentation report.json files: task=crf_table reports=[a,b]")
    reports = [read_report(p) for p in paths]
    cols = columns(reports)
    headers, rows = table1(cols)
    out = {"columns": [{"title": title, "model": r.get("model"), "split": r.get("split"), "frames": r.get("frames"),
                        "crf": r.get("crf"), "pre_crf": {k: r["pre_crf"][k] for k in ("overall_acc", "mean_class_acc",
                                                                                       "miou")},
                        "post_crf": {k: r["post_crf"][k] for k in ("overall_acc", "mean_class_acc", "miou")}}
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
