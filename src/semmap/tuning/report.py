"""task=tune's pages: report.md and report.html from report.json's contents."""

from __future__ import annotations

from pathlib import Path

from semmap.evaluation.report import html_figure, html_page, html_paragraph, html_table, markdown_table, num, pct
from semmap.utils.io import write_text_atomic


def timing_rows(report: dict) -> tuple[list[str], list[list]]:
    """The shape of the paper's Table 2: range of measured times and held-out RMSE of each model."""
    tf = report["timing_fit"]
    headers = ["", "Range (ms)", "RMSE (ms, held out)", "RMSE (ms, fit)", "samples fit / held out"]
    rows = [[label, f"{tf[k]['range_ms'][0]:.1f}–{tf[k]['range_ms'][1]:.1f}", num(tf[k]["rmse_ms"]),
             num(tf[k]["fit_rmse_ms"]), f"{tf[k]['samples']['fit']} / {tf[k]['samples']['heldout']}"]
            for label, k in (("Network inference time", "net"), ("CRF inference time", "crf"),
                             ("Network + CRF (I >= 1)", "total")) if k in tf]
    return headers, rows


def accuracy_rows(report: dict) -> tuple[list[str], list[list]]:
    headers = ["w", "I", "samples", "overall (%)", "± SE", "per-class (%)", "± SE"]
    rows = [[f"{r['w']:g}", r["I"], r["n"], pct(r["overall"]), pct(r["overall_se"], 2), pct(r["per_class"]),
             pct(r["per_class_se"], 2)] for r in report["accuracy_model"]]
    return headers, rows


def accuracy_fit_text(fit: dict) -> str:
    """Which accuracy model predicts, and the leave-one-out errors of both."""
    loo = fit["loo_rmse"]
    text = (f"Predictions use the `{fit['kind']}` model. Leave-one-out RMSE of the sample accuracies (points, "
            f"overall / per-class): mean per (w, I) {pct(loo['mean']['overall'])} / {pct(loo['mean']['per_class'])}, "
            f"with linear terms in r and c {pct(loo['additive']['overall'])} / {pct(loo['additive']['per_class'])}.")
    ft = fit.get("f_test", {})
    if ft:
        text += (" F-test of the linear terms (overall / per-class): p = "
                 f"{num(ft['overall']['p'], 3)} / {num(ft['per_class']['p'], 3)}; `auto` adds them below p = "
                 f"{fit['significance']:g}.")
    if fit.get("slopes"):
        sl = fit["slopes"]
        text += (f" Their slopes (points per unit): overall r {pct(sl['overall']['r'])}, c {pct(sl['overall']['c'])}; "
                 f"per-class r {pct(sl['per_class']['r'])}, c {pct(sl['per_class']['c'])}.")
    return text


def mi_rows(report: dict) -> tuple[list[str], list[list]]:
    mi = report["mutual_information"]
    names = ["r", "c", "rc", "I_given_w"]
    headers = ["accuracy", "r (given w, I)", "c (given w, I)", "r·c (given w, I)", "I (given w)"]
    rows = [[label, *(num(mi[t].get(n), 4) for n in names)] for label, t in (("overall", "overall"),
                                                                             ("per-class", "per_class")) if t in mi]
    return headers, rows


def front_rows(report: dict) -> tuple[list[str], list[list]]:
    headers = ["w", "r", "c", "s", "I", "overall (%)", "per-class (%)", "density", "ms / inference frame",
               "ms / keyframe"]
    rows = [[f"{r['w']:g}", f"{r['r']:.3f}", f"{r['c']:.3f}", r["s"], r["I"], pct(r["pred_overall_acc"]),
             pct(r["pred_class_acc"]), f"{r['density']:.3f}", num(r["pred_ms"]), num(r["ms_per_keyframe"])]
            for r in report["front"]]
    return headers, rows


def validation_rows(report: dict) -> tuple[list[str], list[list]]:
    headers = ["w", "r", "c", "s", "I", "overall (%) pred ± held-out RMSE / measured ± SE",
               "per-class (%) pred ± held-out RMSE / measured ± SE", "ms pred (now) / measured",
               "points pred / measured", "within bands (acc, class, ms)"]
    rows = []
    for v in report["validation"]:
        p, m, w = v["predicted"], v["measured"], v["within"]
        rows.append([f"{v['w']:g}", f"{v['r']:.3f}", f"{v['c']:.3f}", v["s"], v["I"],
                     f"{pct(p['overall_acc'])} ± {pct(p.get('overall_rmse', p['overall_se']))} / "
                     f"{pct(m['overall_acc'])} ± {pct(m['overall_se'])}",
                     f"{pct(p['class_acc'])} ± {pct(p.get('class_rmse', p['class_se']))} / {pct(m['class_acc'])} ± "
                     f"{pct(m['class_se'])}",
                     f"{num(p['ms'])} ({num(p.get('ms_now', p['ms']))} ± {num(p.get('rmse_ms_now', p['rmse_ms']))})"
                     f" / {num(m['ms'])}",
                     f"{p['points']:.0f} / {m['points']}",
                     " ".join("yes" if w[k] else "no" for k in ("overall_acc", "class_acc", "ms"))])
    return headers, rows


def density_rows(report: dict) -> tuple[list[str], list[list]]:
    headers = ["r", "c", "s", "inference frames", "points", "r² c² / s", "model / measured - 1 (%)"]
    rows = [[f"{d['r']:.3f}", f"{d['c']:.3f}", d["s"], d["inference_frames"], d["points"], f"{d['density']:.3f}",
             f"{100 * d['rel_error']:+.2f}"] for d in report["density_fit"]["runs"]]
    return headers, rows


def sections(report: dict) -> list[tuple[str, str, tuple]]:
    """(title, the text above the table, (headers, rows)) in page order."""
    df, mi = report["density_fit"], report["mutual_information"]
    b = report["validation_bands"]
    return [
        ("Timing model (the paper's Table 2)", f"Measured on this machine ({report['device']}, CRF backend "
         f"{report['crf_backend']}), the median of {report['samples']['timing_frames']} new frames per setting. "
         f"Network: {report['timing_fit']['net']['basis']}; crf_slowdown "
         f"{100 * report['timing_fit']['net'].get('crf_slowdown', 0.0):+.1f}%. "
         f"CRF: {report['timing_fit']['crf']['basis']}.",
         timing_rows(report)),
        ("Accuracy model (the paper's Fig. 4)", f"{report['samples']['accuracy']} settings, each scored on "
         f"{report['samples']['frames_per_sample']} random frames of {', '.join(report['scenes'])}: the single-view "
         "map's labels rendered into those frames against ground truth. The table is the mean per (w, I). "
         + accuracy_fit_text(report["accuracy_fit"]), accuracy_rows(report)),
        ("What r and c tell about accuracy once (w, I) is known", f"{mi['method']}; {mi['cells']} cells, "
         f"{mi['samples']} samples. The last column is the same estimator on the CRF iterations given w, for scale.", mi_rows(report)),
        ("Density model", f"Single-view map point counts of {df['scene']} against r² c² / s: "
         f"{df['points_per_unit']:.0f} points per unit density, error at most {100 * df['max_rel_error']:.2f}% "
         f"(mean {100 * df['mean_rel_error']:.2f}%).", density_rows(report)),
        ("Pareto front", f"Keyframe interval {report['keyframe_ms']:.0f} ms ({report['keyframe']['source']}); "
         f"{report['feasible']} of {report['samples']['candidates']} candidates are real-time, {report['on_front']} "
         f"on the front of {report['objective'].replace('_', '-')} accuracy against density.", front_rows(report)),
        ("Validation: the real pipeline on the whole scene", f"{report['validation_scene']}, every s-th keyframe; "
         f"bands: accuracy within {b['accuracy_rmse']:g} of the prediction's held-out error (the accuracy model's "
         f"leave-one-out RMSE) and the measurement's standard error over its views, combined, time within "
         f"{b['time_rmse']:g} held-out RMSEs of what is predicted (the network alone at I = 0, network and CRF "
         "as one at I >= 1), the prediction scaled to the machine's speed now: "
         f"{len(report.get('machine_drift', {}).get('samples', []))} timing samples measured again just before "
         f"these runs ran at {report.get('machine_drift', {}).get('factor', 1.0):.3f}x their first time "
         "(other load on the machine, clock changes).",
         validation_rows(report)),
    ]


FIGURES = (("accuracy", "accuracy per (w, I) with standard errors"), ("front", "the Pareto front among all settings"),
           ("timing", "timing models against measured times"))


def write_report(report: dict, output_dir: Path) -> None:
    title = f"Real-time tuning on {report['data']}"
    md, blocks = [f"# {title}", ""], []
    if report.get("message"):
        md += [f"**{report['message']}**", ""]
        blocks.append(html_paragraph(report["message"]))
    c = report.get("chosen")
    if c:
        line = (f"Chosen: w={c['w']:g} r={c['r']:.3f} c={c['c']:.3f} s={c['s']} I={c['I']} (predicted "
                f"{pct(c['pred_overall_acc'])} / {pct(c['pred_class_acc'])}% overall / per-class, density "
                f"{c['density']:.3f}, {c['pred_ms']:.0f} ms per inference frame).")
        md += [line, ""]
        blocks.append(html_paragraph(line))
    for name, text, (headers, rows) in sections(report):
        md += [f"## {name}", "", text, "", markdown_table(headers, rows), ""]
        blocks += [f"<h2>{name}</h2>", html_paragraph(text), html_table(headers, rows)]
    for key, caption in FIGURES:
        fig = report.get("figures", {}).get(key)
        if fig:
            md += [f"![{caption}]({fig})", ""]
            blocks.append(html_figure(fig, caption))
    write_text_atomic(output_dir / "report.md", "\n".join(md))
    write_text_atomic(output_dir / "report.html", html_page(title, blocks))
