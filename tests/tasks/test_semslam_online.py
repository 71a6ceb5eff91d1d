"""evaluate.py task=semslam and task=semslam_ablation end to end on short sequences: every file, finite figures,
ATE as evo computes it from the written files, the field scored in task=maps, real 7-Scenes frames without labels,
a diverging run stopped with the last checkpoint and the trajectory prefix kept, bad input as one line."""

import json
import math

import cv2
import numpy as np
import pytest
import torch

from conftest import SYNTHETIC_OVERRIDE, shared_path
from helpers import assert_user_error, compose_cfg, copy_seven_scenes, run_main
from semmap.formats.trajectory import read_tum
from semmap.neural.checkpoint import load_field

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SCENE = "scene0001_00"
FIELD = ["mapper.image_size=[30,40]", "mapper.field.geo_resolutions=[0.32,0.12]",
         "mapper.field.app_resolutions=[0.32,0.08]", "mapper.field.channels=8", "mapper.sampling.stratified=8",
         "mapper.sampling.surface=4", "mapper.sampling.coarse=16", "mapper.heldout_every=4",
         "mapper.mesh_resolution=0.1", "mapper.mapping.first_iterations=20", "mapper.mapping.iterations=3",
         "mapper.mapping.patches=4", "mapper.mapping.stratified=8", "mapper.mapping.surface=4",
         "mapper.mapping.window=3", "mapper.tracking.iterations=6", "mapper.tracking.pixels=300",
         "mapper.online_margin=1.0", "task.progress=false",
         # this tiny field (20 first iterations on 0.32 m planes) is too rough for the default Gauss-Newton
         # tracker, which follows its cost 11 cm a frame and fails every frame; Adam's small steps keep them
         "mapper.tracking.optimizer=adam"]
SMALL = [SYNTHETIC_OVERRIDE, f"task.scene={SCENE}", "task.frames=9", *FIELD]
REPORT_KEYS = ("miou", "per_class_iou", "input_miou", "depth_l1", "psnr", "ate_rmse", "tracking_failures", "fps",
               "params", "peak_memory_mb", "frames")


def evo_ate(est_path, ref_path) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=1e-4)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return ape.get_statistic(metrics.StatisticsType.rmse)


@pytest.fixture(scope="module")
def online(tmp_path_factory, synthetic):
    out = tmp_path_factory.mktemp("semslam_online")
    result = run_main("evaluate.py", ["task=semslam", *SMALL, f"output_dir={out}"])
    assert result.code == 0, result.stderr[-3000:]
    return out, result


def test_every_file_and_finite_figures(online, synthetic):
    out, result = online
    report = json.loads((out / "report.json").read_text())
    for key in REPORT_KEYS:
        assert key in report, key
    for key in ("miou", "input_miou", "depth_l1", "psnr", "ate_rmse", "fps", "peak_memory_mb"):
        assert math.isfinite(report[key]), (key, report[key])
    assert report["frames"] == 9 and report["poses"] == "semslam" and report["tracked"]
    assert report["input_miou"] == pytest.approx(1.0)  # labels=gt on the held-out frames
    assert 0.0 <= report["miou"] <= 1.0 and report["per_class_iou"]
    assert report["heldout_views"] == 2 and report["keyframes"] >= 2 and report["mappings"] >= 2
    assert 0 <= report["tracking_failures"] <= report["frames"] - 1
    assert set(report["failure_reasons"]) == set(report["failed_frames"]) and len(report["failed_frames"]) == report["tracking_failures"]
    assert all(reason for reason in report["failure_reasons"].values())
    assert report["params"] > 10_000 and report["peak_memory_mb"] > 50
    assert report["compiled"] is False  # mapper.compile's default
    for name in ("trajectory.txt", "mesh.ply", "report.md", "report.html", "figures/renders.png",
                 "figures/trajectory.png", "figures/timeline.png", "frames.csv", "checkpoints/last.ckpt"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "Per-class IoU" in (out / "report.md").read_text() and "<table>" in (out / "report.html").read_text()
    field, meta = load_field(out / "checkpoints" / "last.ckpt")
    assert meta["task"] == "semslam" and meta["frames"] == 9 and sum(p.numel() for p in field.parameters()) == report["params"]
    assert "frames/s" in result.stdout


def test_the_trajectory_is_tum_and_its_ate_is_evos(online, synthetic, tmp_path):
    out, _ = online
    report = json.loads((out / "report.json").read_text())
    trajectory = read_tum(out / "trajectory.txt")
    assert len(trajectory) == 9
    frames = synthetic.select_scenes([SCENE])
    assert torch.allclose(trajectory.T_wc[0], frames[0].T_wc, atol=1e-6)  # started at the first frame's own pose
    from semmap.formats.trajectory import write_tum
    from semmap.types import Trajectory

    ref = write_tum(tmp_path / "ref.txt", Trajectory(torch.tensor([float(frames[i].timestamp) for i in range(9)]),
                                                     torch.stack([frames[i].T_wc for i in range(9)])))
    assert report["ate_rmse"] == pytest.approx(evo_ate(out / "trajectory.txt", ref), rel=1e-4, abs=1e-6)


def test_frames_csv_tells_each_frame(online):
    import csv

    out, _ = online
    report = json.loads((out / "report.json").read_text())
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert [int(r["index"]) for r in rows] == list(range(9))
    assert rows[0]["tracked"] == "0" and rows[0]["mapped"] == "1" and rows[0]["keyframe"] == "1"
    assert all(r["tracked"] == "1" and float(r["track_ms"]) > 0 for r in rows[1:])
    assert [r["frame"] for r in rows if r["failed"] == "1"] == report["failed_frames"]
    assert sum(r["heldout"] == "1" for r in rows) == report["heldout_views"]
    assert sum(r["mapped"] == "1" for r in rows) == report["mappings"]
    errors = np.array([float(r["error_m"]) for r in rows])
    assert math.sqrt(float(np.mean(errors ** 2))) == pytest.approx(report["ate_rmse"], rel=1e-4, abs=1e-7)
    trajectory = read_tum(out / "trajectory.txt")
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    assert np.allclose(xyz, trajectory.T_wc[:, :3, 3].numpy(), atol=1e-5)
    assert "figures/timeline.png" in report["files"]["figures"] and report["files"]["frames"] == "frames.csv"


def test_the_field_it_leaves_is_a_map(online, tmp_path):
    out, _ = online
    result = run_main("evaluate.py", ["task=maps", SYNTHETIC_OVERRIDE, f"task.scenes=[{SCENE}]", "data.every_n=3",
                                      "data.image_size=[60,80]", "map.methods=[single_view,semslam]",
                                      f"map.semslam.ckpt_path={out / 'checkpoints' / 'last.ckpt'}",
                                      "map.semslam.render_scale=0.4", "task.inference_eval_frames=1",
                                      "task.heldout_frames=1", "task.progress=false", "task.figures=false",
                                      f"output_dir={tmp_path}"])
    assert result.code == 0, result.stderr[-3000:]
    methods = json.loads((tmp_path / "report.json").read_text())["methods"]
    assert set(methods) == {"single_view", "semslam"}


def test_given_poses_bypass_the_tracker(synthetic, tmp_path):
    result = run_main("evaluate.py", ["task=semslam", *SMALL, "poses=gt", "task.frames=6", "task.mesh=false",
                                      f"output_dir={tmp_path}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["poses"] == "gt" and not report["tracked"] and report["tracking_ms"] == 0.0
    assert report["tracking_failures"] == 0 and report["ate_rmse"] < 1e-6


def test_real_seven_scenes_frames_without_labels(tmp_path):
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    result = run_main("evaluate.py", ["task=semslam", "data=frames", f"data.root={root}", "labels=none",
                                      "task.frames=8", *FIELD, "mapper.tracking.optimizer=gauss_newton",
                                      "mapper.tracking.guess=orb",
                                      "task.mesh=false", f"output_dir={tmp_path}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["frames"] == 8 and report["labels"] == "none" and report["per_class_iou"] == {}
    assert report["miou"] is None and report["input_miou"] is None  # no labels: no semantic figure
    assert math.isfinite(report["ate_rmse"]) and report["ate"]["matched"] == 8  # against the dataset's poses
    assert math.isfinite(report["depth_l1"])
    # guess=orb brings its motion prior (mapper.tracking.prior_* null), and the report gives it as resolved
    assert (report["tracking"]["prior_translation"], report["tracking"]["prior_rotation_deg"]) == (0.01, 0.5)
    assert report["tracking"]["frame_rgb"] == 30.0  # null: the Gauss-Newton tracker's own weight
    assert report["tracking"]["max_loss_growth"] is None  # the loss-growth rule is off by default


def test_the_orb_guess_gives_real_frames_their_motion(seven_scenes, tmp_path):
    """mapper.tracking.guess=orb on 12 real 7-Scenes frames: no motion for the first frame, then each frame's motion
    since the last is the ground truth's within a centimetre and half a degree. The front end has poses.orb's
    settings, and never its ground-truth anchor."""
    from semmap.geometry.se3 import invert
    from semmap.tasks.semslam_online import MotionFromOrb
    from semmap.neural.tracking import pose_change

    cfg = compose_cfg("evaluate", ["task=semslam", "data=frames", "poses.orb.n_features=1200",
                                   "poses.orb.source.ransac_threshold=3.0", "poses.orb.anchor=gt"], tmp_path)
    motions = MotionFromOrb(cfg.poses.orb.source)
    tracker = motions.stream.tracker
    assert (tracker.extractor.n_features, tracker.ransac_threshold, tracker.anchor) == (1200, 3.0, "identity")
    assert tracker.max_depth == cfg.data.max_depth
    frames = [seven_scenes[i] for i in range(12)]
    given = [motions.step(f) for f in frames]
    assert given[0] is None and all(m is not None for m in given[1:])
    for before, after, motion in zip(frames, frames[1:], given[1:]):
        truth = (invert(before.T_wc.double()) @ after.T_wc.double()).float()
        metres, degrees = pose_change(motion, truth)
        assert metres < 0.01 and degrees < 0.5, (after.frame_id, metres, degrees)


def test_a_diverging_run_stops_cleanly_and_keeps_the_last_checkpoint(synthetic, tmp_path, monkeypatch):
    import semmap.neural.online as online_module
    from semmap.tasks.semslam import run

    real = online_module.step_losses
    calls = {"n": 0}

    def poisoned(*args, **kwargs):
        calls["n"] += 1
        terms = real(*args, **kwargs)
        if calls["n"] > 23:  # the first mapping (20 steps) and the next one (3) go through
            terms["total"] = terms["total"] * float("nan")
        return terms

    monkeypatch.setattr(online_module, "step_losses", poisoned)
    cfg = compose_cfg("evaluate", ["task=semslam", *SMALL], tmp_path)
    from semmap.errors import SemmapError

    with pytest.raises(SemmapError, match=r"frame scene0001_00/\d+ \(index \d+\).*non-finite"):
        run(cfg, tmp_path)
    field, meta = load_field(tmp_path / "checkpoints" / "last.ckpt")  # whole, finite, from before the NaN
    assert all(bool(torch.isfinite(p).all()) for p in field.parameters())
    assert 1 <= meta["frames"] < 9
    prefix = read_tum(tmp_path / "trajectory.txt")
    assert meta["frames"] <= len(prefix) < 9
    assert not (tmp_path / "report.json").exists()


def test_ablation_two_rows_per_table(synthetic, tmp_path):
    result = run_main("evaluate.py", ["task=semslam_ablation", *SMALL, "task.frames=6", "task.rows=2",
                                      f"output_dir={tmp_path}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    rows = report["rows"]
    assert [(r["table"], r["name"]) for r in rows] == [
        ("losses", "rgb + depth"), ("losses", "rgb + sem + depth"), ("noise", "none"), ("noise", "gaussian 0.1"),
        ("weights", "balanced"), ("weights", "semantic_prior"), ("fusion", "concat"), ("fusion", "cross")]
    for row in rows:
        for key in ("miou", "ate_rmse", "depth_l1", "fps"):
            assert key in row, (row["name"], key)
        assert math.isfinite(row["ate_rmse"]) and row["fps"] > 0
        # every row's field renders its held-out views (a field too rough to show anything reports None)
        assert 0 <= row["miou"] <= 1 and 0 < row["depth_l1"] < 1, (row["name"], row["miou"], row["depth_l1"])
    assert rows[0]["paper"]["replica_miou"] == 60.51 and rows[4]["paper"]["scannet_ate"] == 13.67
    # with labels=gt the noise-free row has the settings of 'rgb + sem + depth': one run, shown twice
    assert rows[2]["same_run_as"] == "losses: rgb + sem + depth"
    assert {k: rows[2][k] for k in ("miou", "ate_rmse", "depth_l1", "fps")} == \
        {k: rows[1][k] for k in ("miou", "ate_rmse", "depth_l1", "fps")}
    assert not any("same_run_as" in r for i, r in enumerate(rows) if i != 2)
    assert rows[0]["miou"] != rows[1]["miou"] or rows[0]["depth_l1"] != rows[1]["depth_l1"]
    text = (tmp_path / "report.md").read_text()
    for title in ("Table 4", "Table 5", "Table 6", "Fusion"):
        assert title in text
    assert "standard deviation" in text and (tmp_path / "report.html").is_file()


def test_ablation_over_seeds_gives_each_seeds_run_and_their_mean(synthetic, tmp_path):
    """task.seeds: a row runs once per seed, each the run `task=semslam seed=N` makes, and shows the means and ranges."""
    run = ["task.frames=6", "labels=gt_noisy", "labels.noise=salt_pepper", "labels.level=0.3"]
    result = run_main("evaluate.py", ["task=semslam_ablation", *SMALL, *run, "task.tables=[fusion]", "task.rows=1",
                                      "task.seeds=[0,1]", f"output_dir={tmp_path / 'ablation'}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "ablation" / "report.json").read_text())
    assert report["seeds"] == [0, 1]
    (row,) = report["rows"]
    assert [r["seed"] for r in row["per_seed"]] == [0, 1]
    single = run_main("evaluate.py", ["task=semslam", *SMALL, *run, "seed=1", "mapper.fusion=concat",
                                      f"output_dir={tmp_path / 'one'}"])
    assert single.code == 0, single.stderr[-3000:]
    alone = json.loads((tmp_path / "one" / "report.json").read_text())
    for key in ("miou", "input_miou", "ate_rmse", "depth_l1"):
        assert row["per_seed"][1][key] == pytest.approx(alone[key], rel=1e-6), key
        values = [r[key] for r in row["per_seed"]]
        assert row[key] == pytest.approx(sum(values) / 2) and row["spread"][key] == [min(values), max(values)]
    # the seeds draw their own fields, pixels and label noise
    assert row["per_seed"][0]["ate_rmse"] != row["per_seed"][1]["ate_rmse"]
    assert row["per_seed"][0]["input_miou"] != row["per_seed"][1]["input_miou"]
    text = (tmp_path / "ablation" / "report.md").read_text()
    assert "once per seed (0, 1)" in text
    low, high = (100 * v for v in row["spread"]["ate_rmse"])
    assert f"({low:.2f}-{high:.2f})" in text


def test_bad_input_is_one_line(synthetic, tmp_path):
    short = run_main("evaluate.py", ["task=semslam", *SMALL, "task.frames=2", f"output_dir={tmp_path / 'short'}"])
    assert_user_error(short, "2 frames", "mapper.mapping.window=3")
    frames = copy_seven_scenes(tmp_path / "seven", frames=4)
    cv2.imwrite(str(frames / "frame-000001.depth.png"), np.zeros((480, 640), np.uint16))
    no_depth = run_main("evaluate.py", ["task=semslam", "data=frames", f"data.root={frames}", "labels=none", *FIELD,
                                        "mapper.mapping.window=2", f"output_dir={tmp_path / 'nodepth'}"])
    assert_user_error(no_depth, "frame-000001", "no depth")
    posed = copy_seven_scenes(tmp_path / "unposed", frames=4)
    (posed / "frame-000000.pose.txt").unlink()
    no_pose = run_main("evaluate.py", ["task=semslam", "data=frames", f"data.root={posed}", "labels=none", *FIELD,
                                       "mapper.mapping.window=2", f"output_dir={tmp_path / 'nopose'}"])
    assert_user_error(no_pose, "first frame", "poses.first")
    elsewhere = run_main("evaluate.py", ["task=maps", "poses=semslam", SYNTHETIC_OVERRIDE, "task.scenes=[scene0001_00]",
                                         "task.progress=false", f"output_dir={tmp_path / 'maps'}"])
    assert_user_error(elsewhere, "poses=semslam", "task=semslam")
    render = run_main("evaluate.py", ["task=semslam", *SMALL, "mapper.tracking.mode=render",
                                      "mapper.tracking.optimizer=gauss_newton",
                                      f"output_dir={tmp_path / 'render'}"])
    assert_user_error(render, "mapper.tracking.mode=render", "mapper.tracking.optimizer=adam")


def test_the_fields_first_weights_come_from_the_seed_alone(tmp_path):
    """Each ablation row builds its field after other rows drew from the global generator: it must start the same."""
    from semmap.tasks.semslam_online import new_field

    cfg = compose_cfg("evaluate", ["task=semslam", *FIELD], tmp_path)
    lo, hi = torch.zeros(3), torch.tensor([2.0, 1.5, 1.0])
    torch.manual_seed(1)
    first = new_field(cfg.mapper, 0, lo, hi, 21, 0)
    state = torch.random.get_rng_state()
    torch.randn(1000)  # what an earlier run draws
    second = new_field(cfg.mapper, 0, lo, hi, 21, 0)
    other = new_field(cfg.mapper, 1, lo, hi, 21, 0, fusion="concat")
    for (name, a), b in zip(first.state_dict().items(), second.state_dict().values()):
        assert torch.equal(a, b), name
    assert not torch.equal(first.geo.scales[1].data, other.geo.scales[1].data) and other.spec["fusion"] == "concat"
    before = torch.random.get_rng_state()
    new_field(cfg.mapper, 0, lo, hi, 21, 0)
    assert torch.equal(torch.random.get_rng_state(), before)  # the global generator is left where it was
    assert not torch.equal(state, before)


def test_mapper_compile_compiles_the_networks_or_says_why_not(tmp_path, monkeypatch):
    from semmap.errors import ConfigError
    from semmap.neural.field import cpp_compiler
    from semmap.tasks.semslam_online import new_field

    cfg = compose_cfg("evaluate", ["task=semslam", *FIELD, "mapper.compile=true"], tmp_path)
    lo, hi = torch.zeros(3), torch.tensor([2.0, 1.5, 1.0])
    if cpp_compiler() is not None:
        field = new_field(cfg.mapper, 0, lo, hi, 21, 0)
        assert field.compiled and field.networks[1]._orig_mod is field.fusion
    plain = new_field(compose_cfg("evaluate", ["task=semslam", *FIELD], tmp_path).mapper, 0, lo, hi, 21, 0)
    assert plain.networks == (plain.shape, plain.fusion, plain.decoders) and not plain.compiled
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(ConfigError, match=r"mapper.compile=true: .*C\+\+ compiler"):
        new_field(cfg.mapper, 0, lo, hi, 21, 0)
