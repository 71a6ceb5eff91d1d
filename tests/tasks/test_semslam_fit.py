"""train.py experiment=semslam end to end on a small synthetic scene: report, checkpoint and resume, TensorBoard,
mesh; the field scored beside the other maps in task=maps; bad input as one line."""

import json
import math

import numpy as np
import pytest
import torch

from conftest import SYNTHETIC_OVERRIDE
from helpers import assert_user_error, run_main
from semmap.errors import SemmapError
from semmap.neural.checkpoint import load_field
from semmap.neural.field import cpp_compiler
from semmap.types import RGBDFrame

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SCENE = "scene0001_00"
SMALL = [SYNTHETIC_OVERRIDE, f"task.scene={SCENE}", "data.every_n=3", "mapper.image_size=[24,32]",
         "mapper.field.geo_resolutions=[0.4,0.2]", "mapper.field.app_resolutions=[0.4,0.2]", "mapper.field.channels=4",
         "mapper.sampling.stratified=8", "mapper.sampling.surface=4", "mapper.sampling.coarse=16", "mapper.patches=4",
         "mapper.heldout_every=4", "mapper.mesh_resolution=0.1", "trainer.enable_progress_bar=false",
         "trainer.log_every_n_steps=1",
         "task.progress=false"]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory, synthetic):
    root = tmp_path_factory.mktemp("semslam")
    first = run_main("train.py", ["experiment=semslam", *SMALL, "trainer.max_steps=6", "trainer.val_check_interval=3",
                                  f"output_dir={root / 'first'}"])
    assert first.code == 0, first.stderr[-3000:]
    last = root / "first" / "checkpoints" / "last.ckpt"
    # resumed with the networks compiled (where a C++ compiler is): an eager run's checkpoint goes on in a compiled field
    resumed = run_main("train.py", ["experiment=semslam", *SMALL, "trainer.max_steps=9", "trainer.val_check_interval=3",
                                    f"mapper.compile={cpp_compiler() is not None}", f"ckpt_path={last}",
                                    f"output_dir={root / 'resumed'}"])
    assert resumed.code == 0, resumed.stderr[-3000:]
    return root


def test_report_checkpoint_panels_and_mesh(fitted):
    report = json.loads((fitted / "first" / "report.json").read_text())
    for key in ("miou", "per_class_iou", "input_miou", "depth_l1", "psnr", "params", "peak_memory_mb",
                "ms_per_iteration"):
        assert key in report, key
    assert report["iterations"] == 6 and report["scene"] == SCENE
    assert 0.0 <= report["input_miou"] <= 1.0 and report["params"] > 1000 and report["peak_memory_mb"] > 50
    assert report["loss_last"]["total"] < report["loss_first"]["total"]
    field, meta = load_field(fitted / "first" / "checkpoints" / "last.ckpt")
    assert meta["scene"] == SCENE and meta["labels"] == "gt" and field.spec["fusion"] == "cross_self"
    assert sum(p.numel() for p in field.parameters()) == report["params"]
    events = list((fitted / "first" / "tensorboard").rglob("events.out.tfevents.*"))
    assert events
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(events[0].parent), size_guidance={"images": 0})
    acc.Reload()
    assert {"train/rgb", "train/sem", "train/depth", "train/sdf", "val/depth_l1"} <= set(acc.Tags()["scalars"])
    assert "val/input_over_rendered" in acc.Tags()["images"]
    from plyfile import PlyData

    ply = PlyData.read(str(fitted / "first" / "mesh.ply"))
    assert {"vertex", "face"} <= {e.name for e in ply.elements}


def test_a_field_of_nyu40_classes_renders_them_in_their_names_and_colours(tmp_path, synthetic):
    from plyfile import PlyData

    from semmap.class_sets import NYU40

    out = tmp_path / "nyu"
    result = run_main("train.py", ["experiment=semslam", *SMALL, "classes=nyu40", "trainer.max_steps=6",
                                   "trainer.val_check_interval=3", f"output_dir={out}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert len(report["per_class_iou"]) >= 3 and set(report["per_class_iou"]) <= set(NYU40.names[1:])
    field, _ = load_field(out / "checkpoints" / "last.ckpt")
    assert field.num_classes == NYU40.num_classes
    vertex = PlyData.read(str(out / "mesh.ply"))["vertex"]
    labels = np.asarray(vertex["label"]).astype(np.int64)
    colours = np.stack([np.asarray(vertex[c]) for c in ("red", "green", "blue")], axis=1)
    assert labels.size and (colours == NYU40.palette[labels]).all()


def test_resume_continues_from_the_checkpoint(fitted):
    report = json.loads((fitted / "resumed" / "report.json").read_text())
    assert report["iterations"] == 9 and report["resumed_from"].endswith("last.ckpt")
    assert report["compiled"] is (cpp_compiler() is not None) and json.loads((fitted / "first" / "report.json").read_text())["compiled"] is False
    assert math.isfinite(report["loss_last"]["total"]) and math.isfinite(report["depth_l1"])
    saved = torch.load(fitted / "first" / "checkpoints" / "last.ckpt", weights_only=True)
    assert saved["global_step"] == 6


def test_the_field_is_scored_beside_the_other_maps(fitted, tmp_path):
    ckpt = fitted / "resumed" / "checkpoints" / "last.ckpt"
    result = run_main("evaluate.py", ["task=maps", SYNTHETIC_OVERRIDE, f"task.scenes=[{SCENE}]", "data.every_n=3",
                                      "data.image_size=[60,80]", "map.methods=[single_view,semslam]",
                                      f"map.semslam.ckpt_path={ckpt}", "map.semslam.render_scale=0.4",
                                      "task.inference_eval_frames=1", "task.heldout_frames=1", "task.progress=false",
                                      "task.figures=false", f"output_dir={tmp_path}"])
    assert result.code == 0, result.stderr[-3000:]
    methods = json.loads((tmp_path / "report.json").read_text())["methods"]
    assert set(methods) == {"single_view", "semslam"}
    own = {"points"}  # the single-view map's own statistic; the field reports its params and observations
    assert set(methods["single_view"]) - own <= set(methods["semslam"])
    assert 0.0 <= methods["semslam"]["heldout"]["overall_acc"] <= 1.0 and methods["semslam"]["params"] > 1000
    assert (tmp_path / "maps" / "semslam.pt").is_file() and (tmp_path / "maps" / "semslam.ply").is_file()


def test_bounds_that_miss_the_cameras_are_one_line(tmp_path, synthetic):
    result = run_main("train.py", ["experiment=semslam", *SMALL, "mapper.bounds=[[0,0,0],[0.1,0.1,0.1]]",
                                   f"output_dir={tmp_path}"])
    assert_user_error(result, "mapper.bounds", "does not contain the cameras")
    assert not (tmp_path / "checkpoints").exists() or not any((tmp_path / "checkpoints").iterdir())


def test_a_diverging_loss_stops_with_a_clear_message(tmp_path, synthetic):
    result = run_main("train.py", ["experiment=semslam", *SMALL, "mapper.grid_lr=1e30", "mapper.network_lr=1e30",
                                   "trainer.max_steps=40", "trainer.val_check_interval=1", f"output_dir={tmp_path}"])
    assert_user_error(result, "non-finite", "last checkpoint")
    kept = tmp_path / "checkpoints" / "last.ckpt"
    assert kept.is_file()
    field, _ = load_field(kept)  # the kept checkpoint is a good one: finite weights
    assert all(bool(torch.isfinite(p).all()) for p in field.parameters())


def test_frames_without_depth_are_refused():
    from semmap.tasks.semslam_fit import labelled_views
    from semmap.tracking.source import PoseTrack

    K = torch.tensor([[10.0, 0, 3.5], [0, 10.0, 3.5], [0, 0, 1]], dtype=torch.float64)
    frame = RGBDFrame(rgb=torch.zeros(3, 8, 8), depth=torch.zeros(1, 8, 8), K=K, T_wc=torch.eye(4), scene="s",
                      frame_id="0")
    track = PoseTrack([torch.eye(4)], torch.zeros(1, dtype=torch.float64), ["s"], ["0"], [0])
    with pytest.raises(SemmapError, match="s/0 has no depth"):
        labelled_views([frame], track, lambda f: None, (8, 8), progress=False)


def test_a_segmenter_gives_probabilities_and_features(tmp_path, synthetic):
    from semmap.models import mobilenet_rgbd, save_segmenter

    torch.manual_seed(0)
    ckpt = save_segmenter(mobilenet_rgbd(width_mult=0.25).eval(), tmp_path / "seg.ckpt", max_depth=10.0)
    result = run_main("train.py", ["experiment=semslam", *SMALL, "data.every_n=6", "labels=segmenter",
                                   f"labels.ckpt_path={ckpt}", "trainer.max_steps=2", "trainer.val_check_interval=2",
                                   f"output_dir={tmp_path / 'run'}"])
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["labels"] == "segmenter" and "feat" in report["loss_first"]  # the feature loss is on
    field, _ = load_field(tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert field.feature_dim > 0


def test_labels_segmenter_without_a_checkpoint_is_one_line(tmp_path):
    result = run_main("train.py", ["experiment=semslam", *SMALL, "labels=segmenter", f"output_dir={tmp_path}"])
    assert_user_error(result, "labels.ckpt_path")
