"""task=summarize: task=maps runs of separate scenes (a Hydra multirun, one job per scene) merged into the one
report.json a single run over all those scenes writes: the same keys, 2D scores from the merged confusions."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from semmap.errors import ConfigError, DataError
from semmap.tasks.map_report import write_report
from semmap.tasks.maps import combine_scenes, fmt
from semmap.utils.io import read_json, write_json_atomic

SHARED = ("data", "classes", "poses", "labels", "labels_config", "parameters", "resolutions", "ray_casting")  # must agree


def read_run(folder: Path) -> dict:
    """A finished task=maps run's report.json (DataError naming the file when it is not one)."""
    path = Path(folder) / "report.json"
    if not path.is_file():
        raise DataError(path, "not found: task.runs lists folders of finished task=maps runs")
    report = read_json(path, "a task=maps report")
    if not isinstance(report, dict) or report.get("task") != "maps":
        raise DataError(path, "is not the report of a task=maps run")
    missing = [s for s, r in report.get("per_scene", {}).items() if "scores_2d" not in r]
    if missing or "per_scene" not in report:
        raise DataError(path, "holds no per-scene scores_2d (written by an older semmap): run task=maps again")
    return report


def merge_runs(runs: list[Path]) -> dict:
    """The report of a single task=maps run over the scenes of all `runs`, from their reports."""
    reports = [read_run(r) for r in runs]
    first = reports[0]
    for run, report in zip(runs[1:], reports[1:]):
        for key in SHARED:
            if report.get(key) != first.get(key):
                raise ConfigError(f"task.runs: {runs[0]} and {run} differ in {key} ({first.get(key)} and "
                                  f"{report.get(key)}): only runs of the same settings merge")
    per_scene, where = {}, {}
    for run, report in zip(runs, reports):
        for scene, block in report["per_scene"].items():
            if scene in per_scene:
                raise ConfigError(f"task.runs: scene {scene} is in both {where[scene]} and {run}")
            per_scene[scene], where[scene] = block, run
    order = list(first["methods"])
    methods, frames = combine_scenes(per_scene, order)
    return {"task": "maps", **{k: first.get(k) for k in SHARED}, "scenes": list(per_scene), "frames": frames,
            "methods": methods, "per_scene": per_scene,
            "map_files": [str(Path(run) / f) for run, r in zip(runs, reports) for f in r.get("map_files", [])],
            "runs": [str(r) for r in runs]}


def run(cfg: DictConfig, output_dir: Path) -> dict:
    runs = [Path(r) for r in (cfg.task.get("runs") or [])]
    if not runs:
        raise ConfigError("task=summarize needs task.runs=[DIR,...]: folders of task=maps runs")
    report = merge_runs(runs)
    if cfg.task.get("figures", True):
        from semmap.evaluation.map_figures import resolution_plot

        report["figures"] = {"accuracy_vs_resolution": resolution_plot(report, output_dir /
                                                                        "accuracy_vs_resolution.png")}
    write_json_atomic(output_dir / "report.json", report)
    write_report(report, output_dir)
    for key, b in report["methods"].items():
        print(f"{key:>14s}: acc {fmt(b['overall_acc'])}  mIoU {fmt(b['miou'])}  held-out acc "
              f"{fmt(b['heldout']['overall_acc'])}")
    print(f"{len(report['scenes'])} scenes of {len(runs)} runs: {output_dir / 'report.json'}")
    return report


__all__ = ["merge_runs", "run"]
