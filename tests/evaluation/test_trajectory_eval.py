import json

import numpy as np
import pytest
import torch

from semmap.evaluation.trajectory import (TrajectoryEvaluationError, associate, compare_trajectories,
                                          evaluate_trajectory)
from semmap.formats.trajectory import read_trajectory, read_tum, write_tum
from semmap.geometry.se3 import make_transform, quat_to_matrix
from semmap.types import Trajectory

from conftest import shared_path
from helpers import run_main

PAIRS = [("fr2_desk_ORB.txt", "fr2_desk_groundtruth.txt", "se3"),
         ("fr2_desk_ORB_kf_mono.txt", "fr2_desk_groundtruth.txt", "sim3"),
         ("freiburg1_xyz-rgbdslam.txt", "freiburg1_xyz-groundtruth.txt", "se3"),
         ("freiburg1_xyz-rgbdslam_drift.txt", "freiburg1_xyz-groundtruth.txt", "none"),
         ("freiburg1_xyz-ORB_kf_mono.txt", "freiburg1_xyz-groundtruth.txt", "sim3")]


def evo_figures(est_path, ref_path, mode):
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    if mode != "none":
        est.align(ref, correct_scale=mode == "sim3")
    out = {"matched": est.num_poses}
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    for name, value in ape.get_all_statistics().items():
        out[f"ate_{name}"] = value
    for relation, key in ((metrics.PoseRelation.translation_part, "rpe_trans_rmse"),
                          (metrics.PoseRelation.rotation_angle_deg, "rpe_rot_rmse_deg")):
        rpe = metrics.RPE(relation, delta=1)
        rpe.process_data((ref, est))
        out[key] = rpe.get_statistic(metrics.StatisticsType.rmse)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("est_name, ref_name, mode", PAIRS)
def test_agrees_with_evo_on_real_trajectories(est_name, ref_name, mode):
    folder = shared_path("evo_tum_trajectories", "test", "data")
    ours = evaluate_trajectory(read_tum(folder / est_name), read_tum(folder / ref_name), mode, max_dt=0.01)
    evo = evo_figures(folder / est_name, folder / ref_name, mode)
    assert ours["matched"] == evo["matched"]
    for key in ("ate_rmse", "ate_mean", "ate_median", "ate_std", "ate_min", "ate_max", "ate_sse"):
        assert ours[key] == pytest.approx(evo[key], abs=1e-6), key
    assert ours["rpe_trans_rmse"] == pytest.approx(evo["rpe_trans_rmse"], abs=1e-6)
    assert ours["rpe_rot_rmse_deg"] == pytest.approx(evo["rpe_rot_rmse_deg"], abs=1e-6)


def test_fr2_desk_orb_figure_stated_by_evo():
    folder = shared_path("evo_tum_trajectories", "test", "data")
    r = evaluate_trajectory(read_tum(folder / "fr2_desk_ORB.txt"), read_tum(folder / "fr2_desk_groundtruth.txt"))
    assert r["matched"] == 2174
    assert round(r["ate_rmse"], 6) == 0.008119
    assert round(r["ate_mean"], 6) == 0.007492 and round(r["ate_median"], 6) == 0.007415
    assert round(r["ate_max"], 6) == 0.0243


def make_ref(n=120, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64) * 0.1 + torch.tensor([0, 0, 0, 1.0], dtype=torch.float64)
    t = torch.cumsum(torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.03, 0)
    return Trajectory(100.0 + torch.arange(n, dtype=torch.float64) / 30.0,
                      make_transform(quat_to_matrix(q / q.norm(dim=-1, keepdim=True)), t))


def similarity_of(ref: Trajectory, R, t, s) -> torch.Tensor:
    """est such that s R est + t = ref (poses: rotations R^T ref, positions (ref - t) R / s)."""
    T = ref.T_wc.clone()
    T[:, :3, :3] = R.T @ T[:, :3, :3]
    T[:, :3, 3] = (T[:, :3, 3] - t) @ R / s
    return T


@pytest.mark.parametrize("mode, s", [("sim3", 0.37), ("se3", 1.0)])
def test_known_similarity_is_recovered_exactly_through_association(mode, s):
    ref = make_ref()
    R = quat_to_matrix(torch.tensor([0.3, -0.5, 0.2, 0.8], dtype=torch.float64))
    t = torch.tensor([2.0, -1.0, 0.5], dtype=torch.float64)
    # the estimate is sampled at every other frame with a time jitter of 3 ms, and lacks its last 10 poses
    keep = torch.arange(0, 110, 2)
    est = Trajectory(ref.timestamps[keep] + 0.003, similarity_of(ref, R, t, s)[keep])
    comp = compare_trajectories(est, ref, mode, max_dt=0.01)
    assert comp.report["matched"] == len(keep) and comp.report["unmatched"] == 0
    assert comp.report["ate_rmse"] < 1e-9 and comp.report["rpe_trans_rmse"] < 1e-9
    assert comp.report["rpe_rot_rmse_deg"] < 1e-6
    assert comp.report["scale"] == pytest.approx(s)
    assert np.allclose(comp.report["alignment"]["R"], R.numpy(), atol=1e-9)
    assert np.allclose(comp.report["alignment"]["t"], t.numpy(), atol=1e-9)
    assert torch.allclose(comp.est_aligned, ref.T_wc[keep], atol=1e-9)


def test_unmatched_poses_are_counted():
    ref = make_ref()
    est = Trajectory(torch.cat([ref.timestamps[:50], ref.timestamps[50:60] + 1000.0]), ref.T_wc[:60])
    pairs = associate(est, ref, 0.01)
    assert len(pairs) == 50
    report = evaluate_trajectory(est, ref, "none")
    assert report["matched"] == 50 and report["unmatched"] == 10 and report["ate_rmse"] == 0.0


def test_no_overlap_in_time_is_a_clear_error():
    ref = make_ref()
    est = Trajectory(ref.timestamps + 500.0, ref.T_wc)
    with pytest.raises(TrajectoryEvaluationError, match="do not overlap in time"):
        evaluate_trajectory(est, ref)


def test_unknown_alignment_is_refused():
    ref = make_ref()
    with pytest.raises(TrajectoryEvaluationError, match="align must be one of"):
        evaluate_trajectory(ref, ref, "affine")


def test_rpe_delta_matches_evo():
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D

    ref = make_ref(seed=1)
    noisy = ref.T_wc.clone()
    noisy[:, :3, 3] += torch.randn(len(ref), 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64) * 0.01
    est = Trajectory(ref.timestamps, noisy)
    ours = evaluate_trajectory(est, ref, "none", delta=5)
    to_evo = lambda tr: PoseTrajectory3D(poses_se3=list(tr.T_wc.numpy()), timestamps=tr.timestamps.numpy())  # noqa
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=5)
    rpe.process_data((to_evo(ref), to_evo(est)))
    assert ours["rpe_trans_rmse"] == pytest.approx(rpe.get_statistic(metrics.StatisticsType.rmse), abs=1e-12)


@pytest.mark.slow
def test_task_trajectory_command_prints_the_evo_figure(tmp_path):
    folder = shared_path("evo_tum_trajectories", "test", "data")
    out = tmp_path / "run"
    proc = run_main("evaluate.py", ["task=trajectory", f"est={folder / 'fr2_desk_ORB.txt'}",
                                    f"ref={folder / 'fr2_desk_groundtruth.txt'}", "align=se3", f"output_dir={out}"])
    assert proc.code == 0, proc.stderr
    result = [line for line in proc.stdout.splitlines() if not line.startswith("[")]  # not the log's lines
    assert result[0].startswith("alignment: se3")
    assert "rmse 0.008119" in proc.stdout
    report = json.loads((out / "report.json").read_text())
    for key in ("ate_rmse", "ate_mean", "ate_median", "ate_max", "rpe_trans_rmse", "rpe_rot_rmse_deg",
                "matched", "unmatched"):
        assert key in report
    assert report["matched"] == 2174 and report["unmatched"] == 2893 - 2174
    assert (out / "trajectory.png").stat().st_size > 10_000
    # the aligned estimate, read back: every estimate pose, and the matched ones give the same ATE with no alignment
    aligned = read_trajectory(out / report["aligned_estimate"])
    assert len(aligned) == 2893
    again = compare_trajectories(aligned, read_trajectory(folder / "fr2_desk_groundtruth.txt"), "none")
    assert again.report["ate_rmse"] == pytest.approx(report["ate_rmse"], abs=1e-6)


def test_task_trajectory_bad_file_is_one_line_error(tmp_path):
    bad = tmp_path / "est.txt"
    bad.write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0\n")
    ref = tmp_path / "ref.txt"
    write_tum(ref, make_ref())
    proc = run_main("evaluate.py", ["task=trajectory", f"est={bad}", f"ref={ref}", f"output_dir={tmp_path / 'run'}"])
    assert proc.code == 2
    assert proc.stderr.strip().splitlines()[-1] == f"error: {bad}: line 2: expected 8 numbers, found 7"


@pytest.mark.parametrize("n_est, n_ref", [(60, 60), (80, 60), (40, 60)])
def test_association_matches_evo_whichever_is_shorter(n_est, n_ref):
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    rng = np.random.default_rng(n_est)
    ref = make_ref(n_ref)
    est_stamps = np.sort(rng.uniform(ref.timestamps[0] - 0.05, ref.timestamps[-1] + 0.05, n_est))
    est = Trajectory(torch.from_numpy(est_stamps), make_ref(n_est, seed=3).T_wc)
    to_evo = lambda tr: PoseTrajectory3D(poses_se3=list(tr.T_wc.numpy()), timestamps=tr.timestamps.numpy())  # noqa
    ref_e, est_e = sync.associate_trajectories(to_evo(ref), to_evo(est), max_diff=0.01)
    pairs = associate(est, ref, 0.01)
    assert np.allclose(est.timestamps.numpy()[pairs.est_index], est_e.timestamps)
    assert np.allclose(ref.timestamps.numpy()[pairs.ref_index], ref_e.timestamps)
