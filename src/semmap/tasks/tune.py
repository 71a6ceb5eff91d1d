"""evaluate.py task=tune: the first paper's real-time tuning (section 5) on this machine.

Measures accuracy samples (settings scored on random frames through single-view maps), timing samples (network and
CRF times of settings on new frames) and density runs (single-view map point counts of a whole scene); fits the
models (semmap.tuning); predicts accuracy, density and time for many candidate settings; keeps the real-time ones
and their Pareto front; runs a few front settings through the real pipeline as validation; writes pareto.json,
samples.json, report.json / .md / .html, figures, and with tune.write_config the chosen setting as a map config.
This module reads the config and writes files; the measuring and fitting are semmap.tuning's.
"""

from __future__ import annotations

import logging
import math
import statistics
import time
from pathlib import Path

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from semmap.class_sets import check_data_classes, configured_class_set
from semmap.errors import ConfigError, DataError, SemmapError
from semmap.models.checkpoint import load_segmenter
from semmap.pipeline import evenly
from semmap.tasks.map_config import choose_scenes
from semmap.tasks.splits import dataset_for
from semmap.tuning.accuracy import AccuracySample, choose_accuracy_model, conditional_mi, fit_accuracy
from semmap.tuning.density import density, fit_density
from semmap.tuning.measure import (FramePool, LabelSources, SceneRun, accuracy_sample, check_mobilenet, density_run,
                                   density_setting, pipeline_run, timing_sample)
from semmap.tuning.pareto import pareto_front, realtime
from semmap.tuning.polynomial import FitError
from semmap.tuning.space import (Setting, accuracy_setting, candidate_settings, cells, parse_shard, sample_rng,
                                 shard_indices, timing_setting)
from semmap.tuning.timing import TimingSample, fit_timing, min_timing_samples
from semmap.utils.io import file_digest, read_json, write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)
WIDTH_KEYS = {0.5: "tune.ckpt_w05", 1.0: "tune.ckpt_w1"}
SAMPLES_VERSION = 1
ACC_BAND = 2.0     # validation: measured accuracy within this many of the prediction's held-out error (the accuracy
                   # model's leave-one-out RMSE) and the measurement's standard error over its views, combined: the
                   # standard error of a fitted mean leaves out the model's misfit (r and c enter linearly)
RMSE_BAND = 2.0    # ... and measured time within this many fitted RMSEs


# --- inputs ----------------------------------------------------------------------------------------------------

def checkpoints(cfg_tune: DictConfig) -> tuple[dict[float, str], dict[float, dict]]:
    """{w: checkpoint path} of the widths given, and their metadata; each must be a MobileNet of its width."""
    paths = {w: str(cfg_tune.get(key.split(".")[1])) for w, key in WIDTH_KEYS.items()
             if cfg_tune.get(key.split(".")[1])}
    if not paths:
        raise ConfigError("task=tune needs tune.ckpt_w05=CKPT and/or tune.ckpt_w1=CKPT (MobileNets of width 0.5 "
                          "and 1.0, from train.py experiment=mobilenet_rgbd_w05 / _w1)")
    metas = {}
    for w, path in paths.items():
        _, meta = load_segmenter(path)
        check_mobilenet(meta, path, w, WIDTH_KEYS[w])
        metas[w] = meta
    return paths, metas


def source_factory(cfg: DictConfig):
    """make(ckpt_path, I) -> the segmenter label source with crf.backend's refiner at I iterations."""
    from semmap.labels.segmenter import SegmenterLabels

    classes = configured_class_set(cfg)  # the data's: each checkpoint's mapped to it where a mapping is known

    def make(path: str, iterations: int):
        refine = instantiate(cfg.crf.refiner, iterations=iterations) if iterations > 0 else None
        return SegmenterLabels(path, refine, iterations, device=str(cfg.device), classes=classes)

    return make


class _Split:
    """What choose_scenes reads of a label source: the checkpoint's metadata and path."""

    def __init__(self, meta: dict, ckpt_path: str):
        self.meta, self.ckpt_path = meta, ckpt_path


def samples_header(cfg: DictConfig, paths: dict[float, str], scenes: list[str]) -> dict:
    """What must agree between runs whose accuracy samples are merged."""
    t = cfg.tune
    return {"version": SAMPLES_VERSION, "data": str(cfg.data.name), "scenes": list(scenes),
            "widths": sorted(paths), "checkpoints": {f"{w:g}": file_digest(p) for w, p in sorted(paths.items())},
            "crf_backend": str(cfg.crf.backend), "accuracy_samples": int(t.accuracy_samples),
            "frames_per_sample": int(t.frames_per_sample), "seed": int(t.seed),
            "min_depth": float(cfg.map.min_depth), "max_depth": float(cfg.map.max_depth)}


def merged_samples(dirs: list[str], header: dict) -> tuple[list[AccuracySample], dict]:
    """The union of the accuracy samples of earlier runs (their DIR/samples.json), refused if their settings differ
    from this run's or they overlap; returns the samples and what was merged."""
    found: dict[int, AccuracySample] = {}
    for d in dirs:
        path = Path(d) / "samples.json"
        data = read_json(path, "tuning samples file")
        if not isinstance(data, dict) or data.get("version") != SAMPLES_VERSION:
            raise DataError(path, "is not a samples file of task=tune (no version 1 header)")
        for key, want in header.items():
            if data.get("header", {}).get(key) != want:
                raise DataError(path, f"was measured with {key}={data.get('header', {}).get(key)!r}, this run has "
                                      f"{want!r}: only runs of the same settings, checkpoints and data merge")
        for d_sample in data.get("accuracy", []):
            try:
                sample = AccuracySample.of(d_sample)
            except (KeyError, TypeError, ValueError):
                raise DataError(path, f"holds a malformed accuracy sample: {str(d_sample)[:120]}") from None
            if sample.index in found:
                raise DataError(path, f"repeats accuracy sample {sample.index} of another merged run: the shards "
                                      "overlap (give each tune.shard=i/n once)")
            found[sample.index] = sample
    if not found:
        raise DataError(", ".join(dirs), "hold no accuracy samples to merge")
    missing = sorted(set(range(header["accuracy_samples"])) - set(found))
    return [found[k] for k in sorted(found)], {"runs": list(dirs), "samples": len(found), "missing": len(missing)}


# --- measuring ---------------------------------------------------------------------------------------------------

def measure_accuracy(indices, widths, seed, pool, sources, frames_per_sample, min_depth, max_depth, progress):
    out = []
    bar = tqdm(indices, desc="accuracy samples", unit="setting", disable=not progress)
    for k in bar:
        setting = accuracy_setting(k, widths, seed)
        # common random frames: the samples of one round over the cells share their frames, so the cells differ
        # by their settings rather than by the frames they drew (and the front is not chosen by frame luck)
        frames = pool.draw(sample_rng(seed, k // len(cells(widths)), "frames"), frames_per_sample)
        sample = accuracy_sample(k, setting, frames, sources(setting.w, setting.I), min_depth, max_depth)
        out.append(sample)
        bar.set_postfix(w=setting.w, I=setting.I, acc=f"{100 * sample.overall_acc:.1f}")
    return out


def measure_timing(count, widths, seed, pool, sources, frames_each, min_depth, max_depth,
                   progress, indices=None) -> list[TimingSample]:
    """Timing samples 0..count-1 (or those of `indices`), each on its own new frames."""
    out = []
    bar = tqdm(range(count) if indices is None else indices, desc="timing samples", unit="setting",
               disable=not progress)
    for k in bar:
        setting = timing_setting(k, count, widths, seed)
        frames = pool.draw(sample_rng(seed, k, "timing frames"), frames_each)
        out.append(timing_sample(setting, frames, sources(setting.w, setting.I), min_depth, max_depth))
        bar.set_postfix(net_ms=f"{out[-1].net_ms:.0f}", crf_ms=f"{out[-1].crf_ms:.0f}")
    return out


CONTROL_SAMPLES = 6  # timing samples measured again just before the validation runs: the machine's drift


def machine_drift(timing: list[TimingSample], again: list[TimingSample], indices: list[int]) -> dict:
    """How much faster or slower the machine runs now than when the timing samples were taken: the median ratio
    of the same settings (on the same frames) measured again to their first measurement."""
    ratios = [(b.net_ms + b.crf_ms) / (timing[k].net_ms + timing[k].crf_ms) for k, b in zip(indices, again)]
    return {"factor": float(statistics.median(ratios)), "ratios": ratios, "samples": list(indices)}


def keyframe_interval(cfg: DictConfig, dataset, scenes: list[str], progress: bool) -> tuple[float, dict]:
    """tune.keyframe_ms in ms, or for `auto` the ORB front end's mean keyframe interval over the scenes."""
    value = cfg.tune.keyframe_ms
    if str(value) != "auto":
        return float(value), {"source": "tune.keyframe_ms"}
    if cfg.poses.name != "orb":
        raise ConfigError("tune.keyframe_ms=auto measures the keyframe rate of the ORB front end: add poses=orb "
                          f"(poses={cfg.poses.name} chooses no keyframes)")
    tracker = instantiate(cfg.poses.source)
    span, keyframes = 0.0, 0
    for scene in scenes:
        frames = dataset.select_scenes([scene])
        stamps = [frames[i].timestamp for i in range(len(frames))]
        steps = np.diff(stamps)
        if len(stamps) < 2 or not np.all(steps > 0):
            raise DataError(scene, "has no increasing frame timestamps: give tune.keyframe_ms in milliseconds")
        span += stamps[-1] - stamps[0] + float(np.median(steps))
        keyframes += len(tracker.run(frames, progress=progress).keyframes)
    if keyframes == 0:
        raise DataError(", ".join(scenes), "the ORB front end made no keyframes: give tune.keyframe_ms")
    return 1000.0 * span / keyframes, {"source": "poses=orb keyframes", "keyframes": keyframes, "seconds": span}


def scene_run(cfg: DictConfig, dataset, scene: str, progress: bool) -> SceneRun:
    frames = dataset.select_scenes([scene])
    track = instantiate(cfg.poses.source).run(frames, progress=progress)
    m = cfg.map
    return SceneRun(frames, track, int(m.keyframe_every), float(m.max_jump_m), float(m.max_jump_deg),
                    float(m.min_depth), float(m.max_depth))


# --- predictions and the front -------------------------------------------------------------------------------------

def predictions(settings: list[Setting], acc_model, timing_model, points_per_unit: float, keyframe_ms: float,
                objective: str) -> list[dict]:
    """pareto.json's rows: each setting with its predicted accuracies, density, time, feasibility and front flag."""
    pred_ms = timing_model.predict(settings)
    dens = density([s.r for s in settings], [s.c for s in settings], [s.s for s in settings])
    feasible = realtime(pred_ms, [s.s for s in settings], keyframe_ms)
    rows = []
    for s, ms, d, ok in zip(settings, pred_ms, dens, feasible):
        rows.append({**s.as_dict(), "pred_overall_acc": acc_model.predict(s, "overall"),
                     "pred_class_acc": acc_model.predict(s, "per_class"),
                     "pred_overall_se": acc_model.se(s, "overall"), "pred_class_se": acc_model.se(s, "per_class"),
                     "density": float(d), "pred_points": float(points_per_unit * d), "pred_ms": float(ms),
                     "ms_per_keyframe": float(ms / s.s), "feasible": bool(ok)})
    key = "pred_overall_acc" if objective == "overall" else "pred_class_acc"
    front = pareto_front([r[key] for r in rows], [r["density"] for r in rows], [r["feasible"] for r in rows])
    for r, on in zip(rows, front):
        r["on_front"] = bool(on)
    return rows


def choose(rows: list[dict], objective: str, how: str, min_density: float) -> dict | None:
    """The front setting to use, among those at least min_density dense: `accuracy_se` the densest whose predicted
    accuracy is within one standard error of the most accurate (the one-standard-error rule: denser maps for a
    difference the samples cannot tell), `accuracy` the most accurate, `density` the densest."""
    key = "pred_overall_acc" if objective == "overall" else "pred_class_acc"
    se = "pred_overall_se" if objective == "overall" else "pred_class_se"
    front = [r for r in rows if r["on_front"] and r["density"] >= min_density]
    if not front:
        return None
    if how == "density":
        return max(front, key=lambda r: (r["density"], r[key]))
    best = max(front, key=lambda r: (r[key], r["density"]))
    if how == "accuracy" or not math.isfinite(best[se]):
        return best
    return max((r for r in front if r[key] >= best[key] - best[se]), key=lambda r: (r["density"], r[key]))


def no_feasible_message(rows: list[dict], keyframe_ms: float) -> str:
    fastest = min(rows, key=lambda r: r["ms_per_keyframe"])
    return (f"no setting meets the real-time deadline of {keyframe_ms:.0f} ms per keyframe (tune.keyframe_ms): the "
            f"fastest of {len(rows)} candidates is w={fastest['w']:g} r={fastest['r']:.3f} c={fastest['c']:.3f} "
            f"s={fastest['s']} I={fastest['I']} at {fastest['pred_ms']:.0f} ms per inference frame, "
            f"{fastest['ms_per_keyframe']:.0f} ms per keyframe; raise tune.max_skip or tune.keyframe_ms "
            "(the fits are in report.json)")


def validate(rows: list[dict], count: int, run: SceneRun, sources, timing_report: dict, accuracy_rmse: dict,
             eval_frames, progress: bool, drift: float = 1.0) -> list[dict]:
    """Up to `count` front settings (spread from most accurate to densest) through the real pipeline; their times
    are judged against the predictions scaled by the machine's drift since the timing samples (machine_drift), their
    accuracies against the accuracy model's held-out error (accuracy_rmse: {'overall', 'per_class'} -> the
    leave-one-out RMSE of the model in use)."""
    front = sorted((r for r in rows if r["on_front"]), key=lambda r: r["density"])
    out = []
    # the held-out RMSE of what is predicted: the network alone at I = 0, network + CRF together at I >= 1
    rmse_net, rmse_total = timing_report["net"]["rmse_ms"], timing_report["total"]["rmse_ms"]
    for r in tqdm(evenly(front, count), desc="validation runs", unit="setting", disable=not progress):
        setting = Setting.of(r)
        measured = pipeline_run(run, setting, sources(setting.w, setting.I), eval_frames)
        rmse = rmse_total if setting.I > 0 else rmse_net
        entry = {**setting.as_dict(), "measured": measured,
                 "predicted": {"overall_acc": r["pred_overall_acc"], "class_acc": r["pred_class_acc"],
                               "overall_se": r["pred_overall_se"], "class_se": r["pred_class_se"],
                               "ms": r["pred_ms"], "points": r["pred_points"], "rmse_ms": rmse,
                               "overall_rmse": accuracy_rmse["overall"], "class_rmse": accuracy_rmse["per_class"],
                               "ms_now": r["pred_ms"] * drift, "rmse_ms_now": rmse * drift}}
        predicted = entry["predicted"]
        band = lambda name: ACC_BAND * math.hypot(predicted[f"{name}_rmse"], measured[f"{name}_se"])  # noqa: E731
        entry["within"] = {
            "overall_acc": abs(measured["overall_acc"] - r["pred_overall_acc"]) <= band("overall"),
            "class_acc": abs(measured["class_acc"] - r["pred_class_acc"]) <= band("class"),
            "ms": abs(measured["ms"] - r["pred_ms"] * drift) <= RMSE_BAND * rmse * drift}
        entry["density_rel_error"] = (r["pred_points"] / measured["points"] - 1.0) if measured["points"] else math.nan
        out.append(entry)
    return out


def tuned_config(chosen: dict, paths: dict[float, str], report_path: Path) -> str:
    """The chosen setting as a map config (with the checkpoint of its width and its CRF iterations)."""
    ckpt = str(Path(paths[float(chosen["w"])]).resolve())
    body = {"map": {"rescale": round(chosen["r"], 4), "crop": round(chosen["c"], 4), "skip": int(chosen["s"]),
                    "tuned": {"w": float(chosen["w"]), "I": int(chosen["I"]), "ckpt_path": ckpt,
                              "pred_overall_acc": round(chosen["pred_overall_acc"], 4),
                              "pred_class_acc": round(chosen["pred_class_acc"], 4),
                              "density": round(chosen["density"], 4), "pred_ms": round(chosen["pred_ms"], 1),
                              "report": str(report_path.resolve())}},
            "crf": {"iterations": int(chosen["I"])}}
    head = ("# @package _global_\n# Written by evaluate.py task=tune: the setting it chose (r, c, s here; w through the "
            "checkpoint, I as\n# crf.iterations). Load it with: python evaluate.py task=maps map=<this file's name> "
            "data=... output_dir=DIR\ndefaults:\n  - default@map\n  - override /labels: segmenter\n  - _self_\n")
    return head + OmegaConf.to_yaml(OmegaConf.create(body))


# --- the task ----------------------------------------------------------------------------------------------------------

def run(cfg: DictConfig, output_dir: Path) -> dict:
    import torch

    if cfg.task.get("threads"):
        torch.set_num_threads(int(cfg.task.threads))
    output_dir = Path(output_dir)
    t, progress = cfg.tune, bool(cfg.task.progress)
    shard = parse_shard(t.shard)
    merge = [str(d) for d in (t.merge or [])]
    if merge and shard != (0, 1):
        raise ConfigError("tune.shard measures one shard, tune.merge fits on finished ones: give one of them")
    paths, metas = checkpoints(t)
    widths = sorted(paths)
    if shard[1] == 1 and int(t.timing_samples) < min_timing_samples(widths):
        raise ConfigError(f"tune.timing_samples={t.timing_samples}: the timing fit needs at least "
                          f"{min_timing_samples(widths)} (its polynomial terms and the CRF's slowdown of the network, "
                          "besides every 4th round held out to measure its error)")
    named = list(cfg.task.get("scenes") or [])
    if named and t.validation_scene and str(t.validation_scene) not in named:
        named.append(str(t.validation_scene))
    dataset = dataset_for(cfg.data, named, "task.scenes / tune.validation_scene")
    if not dataset.has_labels:
        raise ConfigError(f"data={cfg.data.name} has no ground-truth labels: task=tune scores settings against them")
    check_data_classes(dataset, configured_class_set(cfg), str(cfg.data.name), "the tuner's maps")
    first = widths[0]
    scenes = choose_scenes(cfg.task, dataset, _Split(metas[first], paths[first]))
    pool = FramePool(dataset, scenes)
    sources = LabelSources(paths, source_factory(cfg))
    header = samples_header(cfg, paths, scenes)
    min_depth, max_depth = float(cfg.map.min_depth), float(cfg.map.max_depth)
    seconds = {}

    val_scene = str(t.validation_scene) if t.validation_scene else scenes[0]
    if val_scene not in dataset.scenes:
        raise ConfigError(f"tune.validation_scene={val_scene} is not a scene of data={cfg.data.name}")
    if shard[1] == 1:  # measured first: a run that cannot finish stops before the long sampling
        start = time.perf_counter()
        keyframe_ms, keyframe_info = keyframe_interval(cfg, dataset, scenes, progress)
        seconds["keyframes"] = time.perf_counter() - start

    start = time.perf_counter()
    if merge:
        accuracy, merged = merged_samples(merge, header)
    else:
        indices = shard_indices(int(t.accuracy_samples), shard)
        accuracy = measure_accuracy(indices, widths, int(t.seed), pool, sources, int(t.frames_per_sample),
                                    min_depth, max_depth, progress)
        merged = None
    seconds["accuracy"] = time.perf_counter() - start
    shard_text = f"{shard[0]}/{shard[1]}"
    if shard[1] > 1:
        write_json_atomic(output_dir / "samples.json", {"version": SAMPLES_VERSION, "header": header,
                                                         "shard": shard_text,
                                                         "accuracy": [s.as_dict() for s in accuracy]})
        report = {"task": "tune", "shard": shard_text, "samples": {"accuracy": len(accuracy)}, "seconds": seconds}
        write_json_atomic(output_dir / "report.json", report)
        print(f"shard {shard_text}: {len(accuracy)} accuracy samples in {output_dir / 'samples.json'}; fit them with "
              f"task=tune tune.merge=[DIR, ...]")
        return report

    start = time.perf_counter()
    timing = measure_timing(int(t.timing_samples), widths, int(t.seed), pool, sources, int(t.timing_frames),
                            min_depth, max_depth, progress)
    seconds["timing"] = time.perf_counter() - start
    write_json_atomic(output_dir / "samples.json", {"version": SAMPLES_VERSION, "header": header, "shard": None,
                                                     "accuracy": [s.as_dict() for s in accuracy],
                                                     "timing": [s.as_dict() for s in timing]})
    try:
        timing_model, timing_report = fit_timing(timing, widths)
    except FitError as error:
        raise ConfigError(f"tune.timing_samples={t.timing_samples}: {error}") from None
    cells_model = fit_accuracy(accuracy, widths)  # the paper's per-(w, I) means: Fig. 4 and the report's table
    try:
        acc_model, acc_info = choose_accuracy_model(accuracy, widths, str(t.accuracy_model), str(t.objective))
    except ValueError as error:
        raise ConfigError(f"tune.accuracy_model={t.accuracy_model}: {error}") from None
    mi = conditional_mi(accuracy, seed=int(t.seed))

    start = time.perf_counter()
    run_ = scene_run(cfg, dataset, val_scene, progress)
    dens_settings = [density_setting(k, int(t.density_max_skip), int(t.seed)) for k in range(int(t.density_samples))]
    dens_runs = [density_run(run_, s) for s in tqdm(dens_settings, desc="density runs", unit="setting",
                                                     disable=not progress)]
    dens_fit = fit_density([density(s.r, s.c, s.s) for s in dens_settings], [d["points"] for d in dens_runs])
    dens_fit["runs"] = [{"r": s.r, "c": s.c, "s": s.s, **d, "density": float(density(s.r, s.c, s.s)),
                         "rel_error": e} for s, d, e in zip(dens_settings, dens_runs, dens_fit.pop("rel_errors"))]
    dens_fit["scene"] = val_scene
    seconds["density"] = time.perf_counter() - start

    candidates = candidate_settings(int(t.candidates), widths, int(t.max_skip), int(t.seed))
    rows = predictions(candidates, acc_model, timing_model, dens_fit["points_per_unit"], keyframe_ms,
                       str(t.objective))
    feasible = sum(r["feasible"] for r in rows)
    start = time.perf_counter()
    drift = {"factor": 1.0, "ratios": [], "samples": []}
    if feasible and int(t.validate) > 0:  # the machine's speed now against the timing phase's, on the same settings
        control = evenly(list(range(len(timing))), CONTROL_SAMPLES)
        again = measure_timing(int(t.timing_samples), widths, int(t.seed), pool, sources, int(t.timing_frames),
                               min_depth, max_depth, False, indices=control)
        drift = machine_drift(timing, again, control)
    validation = [] if not feasible else validate(rows, int(t.validate), run_, sources, timing_report,
                                                  acc_info["loo_rmse"][acc_info["kind"]], t.eval_frames, progress,
                                                  drift["factor"])
    seconds["validation"] = time.perf_counter() - start
    chosen = choose(rows, str(t.objective), str(t.choose), float(t.min_density)) if feasible else None
    write_json_atomic(output_dir / "pareto.json", rows)
    report = {"task": "tune", "data": str(cfg.data.name), "scenes": scenes, "widths": widths,
              "checkpoints": {f"{w:g}": p for w, p in paths.items()}, "crf_backend": str(cfg.crf.backend),
              "device": str(cfg.device), "objective": str(t.objective),
              "samples": {"accuracy": len(accuracy), "timing": len(timing), "density": len(dens_runs),
                          "candidates": len(rows), "frames_per_sample": int(t.frames_per_sample),
                          "timing_frames": int(t.timing_frames), "merged": merged},
              "timing_fit": timing_report, "keyframe_ms": keyframe_ms, "keyframe": keyframe_info,
              "accuracy_model": cells_model.rows(), "accuracy_fit": acc_info,
              "mutual_information": mi, "density_fit": dens_fit,
              "feasible": feasible, "on_front": sum(r["on_front"] for r in rows),
              "front": [r for r in sorted(rows, key=lambda r: r["density"]) if r["on_front"]],
              "validation": validation, "validation_scene": val_scene, "machine_drift": drift,
              "validation_bands": {"accuracy_rmse": ACC_BAND, "time_rmse": RMSE_BAND},
              "chosen": chosen, "seconds": seconds}
    if not feasible:
        report["message"] = no_feasible_message(rows, keyframe_ms)
    if t.write_config and chosen is not None:
        target = Path(str(t.write_config))
        write_text_atomic(target, tuned_config(chosen, paths, output_dir / "report.json"))
        report["written_config"] = str(target)
    if cfg.task.figures:
        from semmap.tuning.figures import tuning_figures

        report["figures"] = tuning_figures(report, rows, timing, timing_model, output_dir / "figures")
    write_json_atomic(output_dir / "report.json", report)
    from semmap.tuning.report import write_report

    write_report(report, output_dir)
    if not feasible:
        raise SemmapError(report["message"])
    summary(report)
    print(f"report: {output_dir / 'report.json'}, {output_dir / 'report.html'}; front: {output_dir / 'pareto.json'}")
    return report


def summary(report: dict) -> None:
    tf = report["timing_fit"]
    for name in ("net", "crf"):
        lo, hi = tf[name]["range_ms"]
        print(f"{name:>4s} time: {lo:.0f}-{hi:.0f} ms, held-out RMSE {tf[name]['rmse_ms']:.1f} ms")
    print(f"keyframe interval {report['keyframe_ms']:.0f} ms: {report['feasible']} of {report['samples']['candidates']} "
          f"candidates real-time, {report['on_front']} on the front")
    c = report["chosen"]
    if c:
        print(f"chosen: w={c['w']:g} r={c['r']:.3f} c={c['c']:.3f} s={c['s']} I={c['I']}: predicted "
              f"{100 * c['pred_overall_acc']:.1f} / {100 * c['pred_class_acc']:.1f}% overall / per-class, density "
              f"{c['density']:.3f}, {c['pred_ms']:.0f} ms per inference frame")
    if report.get("written_config"):
        print(f"written: {report['written_config']} (evaluate.py task=maps map={Path(report['written_config']).stem})")
