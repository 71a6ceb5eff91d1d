"""Pose sources gt and file (TUM by timestamp, 4x4 rows / KITTI by index, Sim(3) alignment), and task=track."""

import json

import numpy as np
import pytest
import torch
from plyfile import PlyData

from semmap.data.frames import FramesDataset
from semmap.errors import ConfigError, DataError
from semmap.formats.trajectory import write_kitti, write_matrix_rows, write_redwood_log, write_tum
from semmap.geometry.alignment import apply_similarity
from semmap.geometry.se3 import quat_to_matrix
from semmap.tracking.file import TrajectoryFilePoses
from semmap.tracking.gt import GroundTruthPoses
from semmap.types import Trajectory

from conftest import shared_path
from helpers import run_main


@pytest.fixture(scope="module")
def gt_track(seven_scenes):
    return GroundTruthPoses().run(seven_scenes)


def rigid(traj: Trajectory) -> Trajectory:
    """The poses with rotations projected onto SO(3) (7-Scenes stores them orthonormal to ~1e-4 only)."""
    U, _, Vh = torch.linalg.svd(traj.T_wc[:, :3, :3])
    T = traj.T_wc.clone()
    T[:, :3, :3] = U @ Vh
    return Trajectory(traj.timestamps, T)


def test_gt_source_gives_the_dataset_poses(seven_scenes, gt_track):
    assert gt_track.info == {"source": "gt", "frames": 50, "with_pose": 50, "without_pose": 0}
    for i in (0, 17, 49):
        assert torch.equal(gt_track.T_wc[i], seven_scenes[i].T_wc)
    assert gt_track.segment == [0] * 50
    streamed = list(GroundTruthPoses().stream(seven_scenes))
    assert streamed[3][0] == 3 and torch.equal(streamed[3][1], seven_scenes[3].T_wc)


def test_gt_source_leaves_frames_without_pose_out(seven_scenes):
    frames = [seven_scenes[i] for i in range(5)]
    frames[2] = frames[2].with_(T_wc=None)
    track = GroundTruthPoses().run(frames)
    assert track.T_wc[2] is None and track.segment[2] == -1
    assert track.info["without_pose"] == 1 and len(track.trajectory()) == 4


def test_tum_file_associates_by_timestamp_and_counts_missing(tmp_path, seven_scenes, gt_track):
    traj = rigid(gt_track.trajectory())
    keep = [i for i in range(50) if i not in (7, 8, 30)]  # a tracker lost three frames
    path = write_tum(tmp_path / "CameraTrajectory.txt",
                     Trajectory(traj.timestamps[keep] + 0.004, traj.T_wc[keep]))  # 4 ms clock offset
    track = TrajectoryFilePoses(str(path)).run(seven_scenes)
    assert track.info["with_pose"] == 47 and track.info["without_pose"] == 3
    assert [i for i in range(50) if not track.has_pose(i)] == [7, 8, 30]
    for i in keep:
        assert torch.allclose(track.T_wc[i], traj.T_wc[i], atol=1e-8)
    # a tighter tolerance than the offset finds nothing: a clear error, not an empty map
    with pytest.raises(DataError, match="no frame found a pose"):
        TrajectoryFilePoses(str(path), max_dt=0.002).run(seven_scenes)


@pytest.mark.parametrize("writer, fmt", [(write_matrix_rows, "rows4x4"), (write_kitti, "kitti")])
def test_index_formats_associate_by_frame_index_also_when_subsampled(tmp_path, gt_track, writer, fmt):
    path = writer(tmp_path / "poses.txt", gt_track.trajectory())
    every_second = FramesDataset(shared_path("7scenes_tsdf_fusion_python", "data"), every_n=2)
    track = TrajectoryFilePoses(str(path), format=fmt).run(every_second)
    assert track.info["with_pose"] == 25
    for k, frame in enumerate(every_second):
        assert torch.allclose(track.T_wc[k], frame.T_wc, atol=1e-12), frame.frame_id


def test_redwood_log_associates_by_stored_frame_id_with_gaps(tmp_path, seven_scenes, gt_track):
    traj = rigid(gt_track.trajectory())
    ids = [0, 2, 4]  # every second frame has a pose: frame 1 must not take the pose of frame 2
    path = write_redwood_log(tmp_path / "poses.log", ids, Trajectory(traj.timestamps[ids], traj.T_wc[ids]))
    frames = [seven_scenes[i] for i in range(6)]
    track = TrajectoryFilePoses(str(path)).run(frames)
    assert track.info["with_pose"] == 3 and track.info["without_pose"] == 3
    assert [i for i in range(6) if track.has_pose(i)] == [0, 2, 4]
    for i in ids:
        assert torch.allclose(track.T_wc[i], traj.T_wc[i], atol=1e-12)
    assert not torch.allclose(traj.T_wc[2], traj.T_wc[4], atol=1e-3)  # the poses differ, so a shift would show


def test_sim3_alignment_recovers_a_scaled_monocular_trajectory(tmp_path, seven_scenes, gt_track):
    traj = rigid(gt_track.trajectory())
    R = quat_to_matrix(torch.tensor([0.2, 0.1, -0.4, 0.9], dtype=torch.float64))
    t, s = torch.tensor([1.0, -2.0, 0.3], dtype=torch.float64), 0.42
    # the monocular estimate lives in its own frame at its own scale: ref = s R est + t
    est = apply_similarity(traj.T_wc, R.T, -(t @ R) / s, 1 / s)
    path = write_tum(tmp_path / "KeyFrameTrajectory.txt", Trajectory(traj.timestamps, est))
    source = TrajectoryFilePoses(str(path), align="sim3")
    track = source.run(seven_scenes)
    assert track.info["alignment"]["data"]["s"] == pytest.approx(s, rel=1e-7)
    assert list(source.run(seven_scenes).info["alignment"]) == ["data"]  # each run reports its own scenes only
    for i in range(0, 50, 7):
        assert torch.allclose(track.T_wc[i], traj.T_wc[i], atol=1e-6)
    assert torch.allclose(track.trajectory().positions, gt_track.trajectory().positions, atol=1e-6)
    unaligned = TrajectoryFilePoses(str(path), align="none").run(seven_scenes)
    assert not torch.allclose(unaligned.T_wc[0], traj.T_wc[0], atol=1e-2)


def test_file_source_config_errors(tmp_path, seven_scenes):
    with pytest.raises(ConfigError, match="poses.path must be set"):
        TrajectoryFilePoses(None).run(seven_scenes)
    with pytest.raises(ConfigError, match="poses.align must be one of"):
        TrajectoryFilePoses("x.txt", align="affine")
    with pytest.raises(ConfigError, match="poses.format must be one of"):
        TrajectoryFilePoses("x.txt", format="csv")
    with pytest.raises(DataError, match="not found"):
        TrajectoryFilePoses(str(tmp_path / "missing.txt")).run(seven_scenes)
    with pytest.raises(ConfigError, match=r"poses.max_dt must be a positive number, got None"):
        TrajectoryFilePoses("x.txt", max_dt=None)
    with pytest.raises(ConfigError, match=r"poses.fps must be positive, got -1"):
        TrajectoryFilePoses("x.txt", fps=-1)


def test_a_segment_that_cannot_be_aligned_is_reported_not_fatal():
    from semmap.geometry.se3 import make_transform
    from semmap.tasks.track import evaluate_track
    from semmap.tracking.source import PoseTrack

    # segment 0 moves along a curve, segment 1 along a straight line (collinear: se3 alignment is undetermined)
    curve = [torch.tensor([0.1 * k, 0.02 * k * k, 0.0]) for k in range(6)]
    line = [torch.tensor([0.1 * k, 0.0, 0.0]) for k in range(6, 12)]
    poses = [make_transform(torch.eye(3, dtype=torch.float64), p.to(torch.float64)) for p in curve + line]
    track = PoseTrack(poses, torch.arange(12, dtype=torch.float64) / 30, ["s"] * 12, [str(k) for k in range(12)],
                      [0] * 6 + [1] * 6, [T.clone() for T in poses])
    comparisons, units = evaluate_track(track, "se3", 0.01, 1)
    assert list(comparisons) == ["s#segment0"]
    assert units["s#segment0"]["evaluated"] and units["s#segment0"]["ate_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert units["s#segment1"] == {"evaluated": False, "poses": 6, "why": "cannot align the trajectories: points "
                                   "are (nearly) collinear: the rotation is not determined"}
    with pytest.raises(ConfigError, match="align must be one of se3, sim3, none, got 'affine'"):
        evaluate_track(track, "affine", 0.01, 1)
    with pytest.raises(ConfigError, match="rpe_delta must be a whole number of frames >= 1, got 0"):
        evaluate_track(track, "se3", 0.01, 0)


def evaluate(args):
    """evaluate.py ARGS in this process (helpers.run_main): exit status, stdout and stderr as a user's run gives."""
    return run_main("evaluate.py", args)


@pytest.mark.slow
def test_task_track_with_orb_writes_trajectory_map_points_and_report(tmp_path):
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    out = tmp_path / "orb"
    proc = evaluate(["task=track", "data=frames", f"data.root={root}", "poses=orb", "task.progress=false",
                     f"output_dir={out}"])
    assert proc.code == 0, proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    for key in ("ate_rmse", "ate_mean", "ate_median", "ate_max", "rpe_trans_rmse", "rpe_rot_rmse_deg", "matched",
                "unmatched", "fps", "tracking_fps", "keyframes", "map_points", "mean_observations", "lost"):
        assert key in report, key
    assert report["matched"] == 50 and report["lost"] == 0 and report["ate_rmse"] < 0.01
    assert report["mean_observations"] >= 2
    # the trajectory is TUM as evo reads it, the map points a PLY with one vertex per point
    from evo.tools import file_interface

    evo_traj = file_interface.read_tum_trajectory_file(str(out / "trajectory.txt"))
    assert evo_traj.num_poses == 50
    ply = PlyData.read(str(out / "map_points.ply"))
    assert ply["vertex"].count == report["map_points"]
    assert np.mean(ply["vertex"]["observations"]) == pytest.approx(report["mean_observations"], rel=1e-6)
    assert (out / "trajectory.png").stat().st_size > 10_000
    assert "frames/s" in proc.stdout

    # the written trajectory, read back through poses=file, gives the same figures
    out_file = tmp_path / "file"
    proc = evaluate(["task=track", "data=frames", f"data.root={root}", "poses=file",
                     f"poses.path={out / 'trajectory.txt'}", "task.progress=false", f"output_dir={out_file}"])
    assert proc.code == 0, proc.stderr[-2000:]
    again = json.loads((out_file / "report.json").read_text())
    assert again["ate_rmse"] == pytest.approx(report["ate_rmse"], abs=1e-6)
    assert again["without_pose"] == 0


def test_task_track_bad_pose_file_is_a_one_line_error(tmp_path):
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    bad = tmp_path / "traj.txt"
    bad.write_text("0.0 0 0 0 0 0 0 1\n0.1 0 0 nan 0 0 0 1\n")
    proc = evaluate(["task=track", "data=frames", f"data.root={root}", "poses=file", f"poses.path={bad}",
                     "task.progress=false", f"output_dir={tmp_path / 'out'}"])
    assert proc.code == 2
    expected = f"error: {bad}: line 2: holds a value that is not finite (NaN or inf)"
    assert proc.stderr.strip().splitlines()[-1] == expected
