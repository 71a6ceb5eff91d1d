"""evaluate.py task=semslam_ablation: the Sem-SLAM paper's ablations (its Tables 4-6) and the fusion variants,
each row a full online run on one scene, in DIR/report.json (`rows`), report.md and report.html."""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import replace
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict
from tqdm.auto import tqdm

from semmap.errors import ConfigError
from semmap.evaluation.report import html_page, html_paragraph, html_table, markdown_table, num
from semmap.labels.ground_truth import NoisyGroundTruthLabels
from semmap.tasks.semslam_online import ate_of, figures_of, run_online, scene_frames, scores_of, settings_from
from semmap.utils.io import read_text, write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)
TABLES = ("losses", "noise", "weights", "fusion")
TITLES = {"losses": "Table 4: loss terms", "noise": "Table 5: noisy segmentations",
          "weights": "Table 6: loss-weight presets", "fusion": "Fusion (no table in the paper)"}
NOISE_ROWS = (("none", None, 0.0), ("gaussian 0.1", "gaussian", 0.1), ("gaussian 0.3", "gaussian", 0.3),
              ("salt-and-pepper 0.1", "salt_pepper", 0.1), ("salt-and-pepper 0.3", "salt_pepper", 0.3))
FIGURES = ("miou", "input_miou", "depth_l1", "psnr", "fps", "tracking_failures", "params", "ate_rmse")
PRESETS = ("balanced", "semantic_prior", "depth_prior")
FUSIONS = ("concat", "cross", "cross_self")
# The paper's own figures (Replica / ScanNet; ATE in the paper's unstated unit): context, not a target.
PAPER = {
    ("losses", "rgb + depth"): {"replica_ate": 20.59, "replica_miou": 60.51, "scannet_ate": 22.54, "scannet_miou": 63.24},
    ("losses", "rgb + sem + depth"): {"replica_ate": 17.52, "replica_miou": 67.48, "scannet_ate": 14.35,
                                      "scannet_miou": 70.45},
    ("losses", "rgb + sem + feat + depth"): {"replica_ate": 9.47, "replica_miou": 78.25, "scannet_ate": 8.53,
                                             "scannet_miou": 80.56},
    ("noise", "none"): {"replica_miou": 78.25, "scannet_miou": 80.56},
    ("noise", "gaussian 0.1"): {"replica_miou": 75.32, "scannet_miou": 77.43},
    ("noise", "gaussian 0.3"): {"replica_miou": 68.74, "scannet_miou": 70.21},
    ("noise", "salt-and-pepper 0.1"): {"replica_miou": 74.18, "scannet_miou": 76.39},
    ("noise", "salt-and-pepper 0.3"): {"replica_miou": 66.57, "scannet_miou": 68.42},
    ("weights", "balanced"): {"replica_miou": 70.23, "replica_ate": 12.45, "scannet_miou": 72.15, "scannet_ate": 13.67},
    ("weights", "semantic_prior"): {"replica_miou": 73.45, "replica_ate": 10.89, "scannet_miou": 75.32,
                                    "scannet_ate": 11.23},
    ("weights", "depth_prior"): {"replica_miou": 78.22, "replica_ate": 9.45, "scannet_miou": 82.41, "scannet_ate": 8.56},
}


def weight_preset(name: str) -> dict:
    """configs/mapper/weights/<name>.yaml (the config folder this run was composed from)."""
    for folder in config_folders():
        path = folder / "mapper" / "weights" / f"{name}.yaml"
        if path.is_file():
            return OmegaConf.to_container(OmegaConf.create(read_text(path, "weight preset")), resolve=True)
    raise ConfigError(f"no weight preset mapper/weights/{name}.yaml in the config folders")


def config_folders() -> list[Path]:
    folders = []
    try:
        from hydra.core.hydra_config import HydraConfig

        for source in HydraConfig.get().runtime.config_sources:
            if source.schema == "file":
                folders.append(Path(source.path))
    except ValueError:  # not inside a Hydra run (a test calling run directly)
        pass
    return folders + [Path(__file__).resolve().parents[3] / "configs"]


def row_plans(cfg: DictConfig, has_features: bool) -> list[dict]:
    """Every row to run: table, name, and what it changes (weights, label noise, fusion)."""
    _, base, _, _ = settings_from(cfg.mapper)
    plans = []
    tables = list(cfg.task.tables)
    unknown = [t for t in tables if t not in TABLES]
    if unknown:
        raise ConfigError(f"task.tables: {', '.join(unknown)} unknown; choose from {', '.join(TABLES)}")
    limit = cfg.task.get("rows")
    for table in tables:
        rows = []
        if table == "losses":
            rows = [("rgb + depth", {"weights": replace(base, sem=0.0, feat=0.0)}),
                    ("rgb + sem + depth", {"weights": replace(base, feat=0.0)}),
                    ("rgb + sem + feat + depth", {"weights": base, "skip": None if has_features else
                                                  f"labels={cfg.labels.name} gives no features (labels=segmenter "
                                                  "labels.features=true does)"})]
        elif table == "noise":
            rows = [(name, {"noise": (kind, level)}) for name, kind, level in NOISE_ROWS]
        elif table == "weights":
            rows = [(name, {"weights": replace(base, **weight_preset(name))}) for name in PRESETS]
        elif table == "fusion":
            rows = [(name, {"fusion": name}) for name in FUSIONS]
        plans += [{"table": table, "name": name, **change} for name, change in rows[:limit or None]]
    return plans


def run_key(cfg: DictConfig, plan: dict, has_features: bool) -> tuple:
    """What a row's run depends on: its weights (the feature weight only where its labels give features), its label
    source and its fusion. Rows with one key are one run (with labels=gt, 'rgb + sem + depth', noise 'none',
    'depth_prior' and 'cross_self' are all the default run)."""
    weights = plan.get("weights") or settings_from(cfg.mapper)[1]
    if "noise" in plan:
        kind, level = plan["noise"]
        labels, features = ("gt",) if kind is None else ("noisy", kind, level), False
    else:
        labels, features = ("gt",) if cfg.labels.name == "gt" else ("labels", cfg.labels.name), has_features
    if not features:
        weights = replace(weights, feat=0.0)
    return repr(weights), labels, plan.get("fusion") or str(cfg.mapper.fusion)


def label_source_for(cfg: DictConfig, plan: dict):
    """The run's label source, or for a noise row the ground truth corrupted at that row's level."""
    if "noise" not in plan:
        return instantiate(cfg.labels.source)
    kind, level = plan["noise"]
    if kind is None:
        return instantiate({"_target_": "semmap.labels.ground_truth.GroundTruthLabels"})
    return NoisyGroundTruthLabels(kind, level, int(cfg.seed or 0))


def markdown(report: dict) -> str:
    lines = [f"# Sem-SLAM ablations on {report['scene']} ({report['data']}, {report['frames']} frames, "
             f"poses={report['poses']})", "",
             "Each row is a whole online run. Ours: rendered-semantics mIoU and depth L1 on held-out frames, ATE "
             "against the dataset's poses. The paper's columns are its Replica and ScanNet figures, on other data "
             "and a GPU: context, not a target. Gaussian noise levels are standard deviations (labels.level); the "
             "paper calls its level a variance. Rows that would repeat a run with the same settings show that run.", ""]
    seeds = report.get("seeds", [])
    if len(seeds) > 1:
        lines += [f"Each row ran once per seed ({', '.join(map(str, seeds))}): the figures are the means over the "
                  "seeds, with the lowest and highest in brackets; `per_seed` in report.json holds each run.", ""]
    for table in dict.fromkeys(r["table"] for r in report["rows"]):
        rows = [r for r in report["rows"] if r["table"] == table]
        headers = ["row", "mIoU (%)", "input mIoU (%)", "ATE (cm)", "depth L1 (cm)", "fps",
                   "paper Replica mIoU", "paper Replica ATE", "paper ScanNet mIoU", "paper ScanNet ATE"]
        body = []
        for r in rows:
            p = r.get("paper", {})
            if r.get("skipped"):
                body.append([r["name"], f"skipped: {r['skipped']}", "", "", "", "", *paper_cells(p)])
                continue
            name = r["name"] + (f" (the run of {r['same_run_as']})" if r.get("same_run_as") else "")
            body.append([name, *figure_cells(r), *paper_cells(p)])
        lines += [f"## {TITLES[table]}", "", markdown_table(headers, body), ""]
    return "\n".join(lines)


def figure_cells(r: dict) -> list[str]:
    """mIoU, input mIoU, ATE, depth L1 and fps of a row; with several seeds each mean with its range."""
    spread = r.get("spread", {})

    def cell(key: str, scale: float, digits: int) -> str:
        value = r.get(key)
        text = num(None if value is None else scale * value, digits)
        if key in spread:
            lo, hi = spread[key]
            text += f" ({num(scale * lo, digits)}-{num(scale * hi, digits)})"
        return text

    return [cell("miou", 100, 1), cell("input_miou", 100, 1), cell("ate_rmse", 100, 2), cell("depth_l1", 100, 2),
            cell("fps", 1, 2)]


def paper_cells(p: dict) -> list[str]:
    return [num(p.get(k), 2) for k in ("replica_miou", "replica_ate", "scannet_miou", "scannet_ate")]


def html(report: dict) -> str:
    blocks = [html_paragraph("Each row is a whole online run; the paper's columns are context on other data.")]
    if len(report.get("seeds", [])) > 1:
        blocks.append(html_paragraph(f"Means over seeds {', '.join(map(str, report['seeds']))}, the range in brackets."))
    for table in dict.fromkeys(r["table"] for r in report["rows"]):
        rows = [r for r in report["rows"] if r["table"] == table]
        body = [[r["name"], *(["skipped", "", "", ""] if r.get("skipped") else
                               [c for i, c in enumerate(figure_cells(r)) if i != 1]), *paper_cells(r.get("paper", {}))]
                for r in rows]
        blocks.append(html_table(["row", "mIoU (%)", "ATE (cm)", "depth L1 (cm)", "fps", "paper Replica mIoU",
                                  "paper Replica ATE", "paper ScanNet mIoU", "paper ScanNet ATE"], body,
                                 caption=TITLES[table]))
    return html_page(f"Sem-SLAM ablations on {report['scene']}", blocks)


def with_seed(cfg: DictConfig, seed: int) -> DictConfig:
    """The run's config with `seed` (the field's initial weights, the pixels drawn, and the label noise that
    follows `seed`): the run `task=semslam seed=N` makes."""
    seeded = copy.deepcopy(cfg)
    with open_dict(seeded):
        seeded.seed = seed
        # the run's config comes resolved: label seeds that followed `seed` (labels.seed: ${seed}) follow it here
        for key in ("labels.seed", "labels.source.seed"):
            value = OmegaConf.select(cfg, key)
            if value is not None and value == cfg.seed:
                OmegaConf.update(seeded, key, seed)
    return seeded


def run_row(cfg: DictConfig, plan: dict, frames, indices: list[int], progress: bool, desc: str) -> dict:
    """One whole online run with the row's settings -> its FIGURES."""
    source = label_source_for(cfg, plan)
    outcome = run_online(cfg, frames, indices, source, weights=plan.get("weights"), fusion=plan.get("fusion"),
                         progress=progress, desc=desc)
    figures = figures_of(outcome, scores_of(outcome, cfg.mapper, False))
    comparison, _ = ate_of(outcome, str(cfg.task.align))
    return {**{k: figures[k] for k in FIGURES if k != "ate_rmse"},
            "ate_rmse": None if comparison is None else comparison.report["ate_rmse"]}


def over_seeds(runs: list[dict]) -> dict:
    """Each figure's mean over the seeds' runs (None where a run has none), and its range as `spread`."""
    out, spread = {}, {}
    for k in FIGURES:
        values = [r[k] for r in runs]
        if any(v is None or not math.isfinite(v) for v in values):
            out[k] = None if any(v is None for v in values) else math.nan
            continue
        out[k] = sum(values) / len(values)
        spread[k] = [min(values), max(values)]
    return {**out, "spread": spread}


def run(cfg: DictConfig, output_dir: Path) -> dict:
    progress = bool(cfg.task.get("progress", True))
    scene, frames, indices = scene_frames(cfg)
    probe = instantiate(cfg.labels.source)
    if hasattr(probe, "check"):
        probe.check()
    has_features = getattr(probe, "features", False) is True
    plans = row_plans(cfg, has_features)
    seeds = None if cfg.task.get("seeds") is None else [int(s) for s in cfg.task.seeds]
    report = {"task": "semslam_ablation", "scene": scene, "data": cfg.data.name, "labels": cfg.labels.name,
              "poses": cfg.poses.name, "frames": len(indices), "noise_level": "standard deviation",
              "seeds": seeds or [int(cfg.seed or 0)], "rows": []}
    done: dict[tuple, dict] = {}  # run_key -> the row that ran it
    for plan in tqdm(plans, desc="ablation rows", unit="row", disable=not progress):
        row = {"table": plan["table"], "name": plan["name"], "paper": PAPER.get((plan["table"], plan["name"]), {})}
        key = run_key(cfg, plan, has_features)
        desc = f"{plan['table']}: {plan['name']}"
        if plan.get("skip"):
            row["skipped"] = plan["skip"]
        elif key in done:
            first = done[key]
            row.update({k: first[k] for k in (*FIGURES, "spread", "per_seed") if k in first},
                       same_run_as=f"{first['table']}: {first['name']}")
        elif seeds is None:
            row.update(run_row(cfg, plan, frames, indices, progress, desc))
            done[key] = row
        else:
            runs = [{"seed": seed, **run_row(with_seed(cfg, seed), plan, frames, indices, progress,
                                             f"{desc}, seed {seed}")} for seed in seeds]
            row.update(over_seeds(runs), per_seed=runs)
            done[key] = row
        report["rows"].append(row)
        write_json_atomic(output_dir / "report.json", report)  # each finished row is kept if a later one fails
    write_text_atomic(output_dir / "report.md", markdown(report))
    write_text_atomic(output_dir / "report.html", html(report))
    print(markdown(report))
    print(f"report: {output_dir / 'report.md'}")
    return report
