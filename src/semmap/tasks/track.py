"""task=track: run a pose source over a dataset; trajectory (TUM), map points (PLY), ATE/RPE report and figure."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from semmap.errors import ConfigError, DataError
from semmap.evaluation.trajectory import ALIGNMENTS, TrajectoryEvaluationError, compare_trajectories, pooled_report
from semmap.evaluation.trajectory_plot import plot_trajectory_comparison
from semmap.formats.trajectory import write_tum
from semmap.tracking.export import write_map_points_ply
from semmap.tracking.source import PoseTrack
from semmap.utils.io import write_json_atomic

log = logging.getLogger(__name__)
REPORTED_INFO = ("frames", "with_pose", "without_pose", "lost", "relocalised", "restarts", "segments", "keyframes",
                 "map_points", "mean_observations", "mean_inliers", "mean_features", "min_fast_threshold_used",
                 "tracking_fps")


def evaluate_track(track: PoseTrack, align: str, max_dt: float, delta: int):
    """Per (scene, segment) comparisons against the frames' ground truth -> (comparisons, per-unit reports).

    A segment that cannot be compared (too few poses, no overlap in time, a degenerate alignment) is reported with
    evaluated False and why; the others are still evaluated.
    """
    check_evaluation(align, max_dt, delta)
    comparisons, units = {}, {}
    for scene in dict.fromkeys(track.scenes):
        ref = track.ground_truth_trajectory(scene)
        if len(ref) == 0:
            continue
        segments = sorted({track.segment[i] for i in track.valid_indices(scene)})
        for segment in segments:
            est = track.trajectory(scene, segment)
            name = scene if len(segments) == 1 else f"{scene}#segment{segment}"
            if len(est) < delta + 2:
                units[name] = {"evaluated": False, "poses": len(est), "why": "too few poses to align"}
                continue
            try:
                comparisons[name] = compare_trajectories(est, ref, align, max_dt, delta)
            except TrajectoryEvaluationError as error:
                log.warning("%s: not evaluated: %s", name, error)
                units[name] = {"evaluated": False, "poses": len(est), "why": str(error)}
                continue
            units[name] = {"evaluated": True, **comparisons[name].report}
    return comparisons, units


def check_evaluation(align, max_dt, delta) -> None:
    """align, max_dt and rpe_delta are the user's: wrong ones are ConfigErrors, not unevaluated segments."""
    if align not in ALIGNMENTS:
        raise ConfigError(f"align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    if isinstance(max_dt, bool) or not isinstance(max_dt, (int, float)) or not math.isfinite(max_dt) or max_dt <= 0:
        raise ConfigError(f"max_dt must be a positive number of seconds, got {max_dt!r}")
    if isinstance(delta, bool) or not isinstance(delta, (int, float)) or not float(delta).is_integer() or delta < 1:
        raise ConfigError(f"rpe_delta must be a whole number of frames >= 1, got {delta!r}")


def format_summary(report: dict) -> str:
    lines = [f"{report['frames']} frame(s): {report['with_pose']} with a pose, {report['without_pose']} without"
             + (f" (lost {report['lost']}, relocalised {report['relocalised']}, segments {report['segments']})"
                if "lost" in report else "")]
    if report.get("ate_rmse") is not None:
        lines.append(f"ATE (m, align {report['align']}): rmse {report['ate_rmse']:.6f}  mean {report['ate_mean']:.6f}  "
                     f"median {report['ate_median']:.6f}  max {report['ate_max']:.6f};  RPE rmse "
                     f"{report['rpe_trans_rmse']:.6f} m / {report['rpe_rot_rmse_deg']:.4f} deg")
    for name, unit in report["scenes"].items():
        if unit.get("evaluated"):
            lines.append(f"  {name}: ATE rmse {unit['ate_rmse']:.6f} m over {unit['matched']} poses")
    if "keyframes" in report:
        lines.append(f"keyframes {report['keyframes']}, map points {report['map_points']} "
                     f"(mean {report['mean_observations']:.2f} observations each)")
    fps = f"{report['fps']:.1f} frames/s with loading"
    if report.get("tracking_fps"):
        fps += f", {report['tracking_fps']:.1f} frames/s tracking alone"
    lines.append(fps)
    return "\n".join(lines)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    dataset = instantiate(cfg.data.dataset)
    if len(dataset) == 0:
        raise DataError(getattr(dataset, "root", "dataset"), "holds no frames to track")
    source = instantiate(cfg.poses.source)
    start = time.perf_counter()
    track = source.run(dataset, progress=bool(cfg.task.progress))
    seconds = time.perf_counter() - start
    report = {"poses": cfg.poses.name, "align": str(cfg.align), "fps": len(track) / seconds}
    report.update({k: track.info[k] for k in REPORTED_INFO if k in track.info})
    comparisons, units = evaluate_track(track, cfg.align, float(cfg.max_dt), int(cfg.rpe_delta))
    if comparisons:
        report.update(pooled_report(list(comparisons.values())))
    else:
        report["ate_rmse"] = None
    report["scenes"] = units
    scenes = list(dict.fromkeys(track.scenes))
    files = {}
    for scene in scenes:
        traj = track.trajectory(scene)
        if len(traj):
            name = "trajectory.txt" if len(scenes) == 1 else f"trajectory_{scene}.txt"
            files.setdefault("trajectories", []).append(write_tum(output_dir / name, traj).name)
    for name, comparison in comparisons.items():
        png = "trajectory.png" if len(comparisons) == 1 else f"trajectory_{name.replace('#', '_')}.png"
        files.setdefault("figures", []).append(
            plot_trajectory_comparison(comparison, output_dir / png, title=f"{cfg.poses.name} on {name}").name)
    if track.map_points is not None:
        files["map_points"] = write_map_points_ply(output_dir / "map_points.ply", track.map_points).name
    if track.info.get("lost_frames"):
        report["lost_frames"] = [track.frame_ids[i] for i in track.info["lost_frames"]]
    report["files"] = files
    write_json_atomic(output_dir / "report.json", report)
    print(format_summary(report))
    print(f"report: {output_dir / 'report.json'}")
    return report
