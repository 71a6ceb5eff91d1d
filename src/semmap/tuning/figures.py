"""The tuner's figures: accuracy per (w, I) with standard errors (the paper's Fig. 4), the Pareto front among all
candidates with the infeasible ones greyed (Fig. 5), and the timing fits on held-out settings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from semmap.evaluation.figures import plt, save_figure
from semmap.tuning.timing import split

WIDTH_COLOURS = {0.5: "tab:blue", 1.0: "tab:orange"}


def accuracy_figure(model_rows: list[dict], path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, (target, title) in zip(axes, (("overall", "overall accuracy"), ("per_class", "per-class accuracy"))):
        for w in sorted({r["w"] for r in model_rows}):
            rows = sorted((r for r in model_rows if r["w"] == w), key=lambda r: r["I"])
            ax.errorbar([r["I"] for r in rows], [100 * r[target] for r in rows],
                        yerr=[100 * np.nan_to_num(r[f"{target}_se"]) for r in rows], marker="o", capsize=4,
                        color=WIDTH_COLOURS.get(w), label=f"w = {w:g}")
        ax.set_xlabel("CRF iterations I")
        ax.set_title(f"mean {title} (± standard error)")
        ax.set_xticks(range(6))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("%")
    axes[0].legend()
    return save_figure(fig, path)


def front_figure(rows: list[dict], objective: str, validation: list[dict], keyframe_ms: float,
                 points_per_unit: float, path: Path) -> Path:
    """Predicted accuracy against density of every candidate; validation runs at their measured accuracy and
    density (measured points / the density fit's points per unit density)."""
    key = "pred_overall_acc" if objective == "overall" else "pred_class_acc"
    fig, ax = plt.subplots(figsize=(8, 5))
    infeasible = [r for r in rows if not r["feasible"]]
    if infeasible:
        ax.scatter([r["density"] for r in infeasible], [100 * r[key] for r in infeasible], s=6, color="0.8",
                   label=f"not real-time ({len(infeasible)})")
    for w in sorted({r["w"] for r in rows}):
        mine = [r for r in rows if r["feasible"] and r["w"] == w]
        if mine:
            ax.scatter([r["density"] for r in mine], [100 * r[key] for r in mine], s=6, alpha=0.5,
                       color=WIDTH_COLOURS.get(w), label=f"real-time, w = {w:g} ({len(mine)})")
    front = sorted((r for r in rows if r["on_front"]), key=lambda r: r["density"])
    if front:
        ax.step([r["density"] for r in front], [100 * r[key] for r in front], where="post", color="black")
        ax.scatter([r["density"] for r in front], [100 * r[key] for r in front], s=30, color="black",
                   label=f"Pareto front ({len(front)})", zorder=3)
    measured = "overall_acc" if objective == "overall" else "class_acc"
    if validation:
        dens = [v["measured"]["points"] / points_per_unit for v in validation]
        ax.scatter(dens, [100 * v["measured"][measured] for v in validation], marker="*", s=160, color="red",
                   label="validation (measured)", zorder=4)
    ax.set_xlabel("density r² c² / s (1 = every pixel of every keyframe)")
    ax.set_ylabel(f"predicted {objective.replace('_', '-')} accuracy (%)")
    ax.set_title(f"settings and their Pareto front (deadline {keyframe_ms:.0f} ms per keyframe)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    return save_figure(fig, path)


def timing_figure(samples, model, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    fit, held = split(samples)
    for ax, name in zip(axes, ("net", "crf")):
        for part, label, marker in ((fit, "fit", "o"), (held, "held out", "s")):
            part = [s for s in part if name == "net" or s.setting.I > 0]
            if not part:
                continue
            measured = [s.net_ms if name == "net" else s.crf_ms for s in part]
            w = np.array([s.setting.w if name == "net" else s.setting.I for s in part], dtype=float)
            rc = np.array([s.setting.rc for s in part])
            I = np.array([s.setting.I for s in part])  # noqa: E741
            predicted = model.net_ms(w, rc, I) if name == "net" else model.crf_ms(w, rc)
            ax.scatter(measured, predicted, marker=marker, label=label, s=20)
        lims = ax.get_xlim()
        ax.plot(lims, lims, color="0.5", lw=1)
        ax.set_xlabel("measured (ms)")
        ax.set_ylabel("predicted (ms)")
        ax.set_title("network time f_net(w, rc)" if name == "net" else "CRF time f_crf(I, rc)")
        ax.grid(alpha=0.3)
        ax.legend()
    return save_figure(fig, path)


def tuning_figures(report: dict, rows: list[dict], timing, timing_model, folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    out = {"accuracy": accuracy_figure(report["accuracy_model"], folder / "accuracy.png"),
           "front": front_figure(rows, report["objective"], report["validation"], report["keyframe_ms"],
                                 report["density_fit"]["points_per_unit"], folder / "pareto_front.png"),
           "timing": timing_figure(timing, timing_model, folder / "timing_fit.png")}
    return {k: str(v.relative_to(folder.parent)) for k, v in out.items()}
