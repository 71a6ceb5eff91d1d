"""Bad checkpoints and interrupted writes (issue 11): a checkpoint whose weights or outputs are not finite is
refused as the checkpoint's fault by every task that runs it, with no result written; a training run that fails
before its first step leaves no logs or checkpoints; a killed task=maps leaves no map files that a rerun keeps;
atomically written files follow the umask."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from conftest import SYNTHETIC_OVERRIDE, TEST_SCENES
from helpers import assert_user_error, run_main
from semmap.models import mobilenet_rgbd, save_segmenter

SCENE = "scene0000_00"
SMALL = [SYNTHETIC_OVERRIDE, "data.image_size=[60,80]"]
MAPS = ["task=maps", *SMALL, f"task.scenes=[{SCENE}]", "map.resolutions=[0.08]", "task.figures=false",
        "task.progress=false", "task.threads=1"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# -- checkpoints ---------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """nan.ckpt: NaN weights (a diverged training); overflow.ckpt: finite weights whose logits overflow to
    NaN/inf (batch-norm scales of 100 through 14 layers); c10.ckpt: a fine network with 10 classes."""
    root = tmp_path_factory.mktemp("checkpoints")
    torch.manual_seed(0)
    nan = mobilenet_rgbd(width_mult=0.25)
    with torch.no_grad():
        nan.backbone.features[0][0].weight.fill_(float("nan"))
    overflow = mobilenet_rgbd(width_mult=0.25).eval()
    with torch.no_grad():
        for m in overflow.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.fill_(100.0)
    assert all(bool(torch.isfinite(p).all()) for p in overflow.state_dict().values())
    assert not bool(torch.isfinite(overflow(torch.rand(1, 4, 60, 80) * 2 - 1)).all())  # the case is real
    return {"nan": save_segmenter(nan, root / "nan.ckpt", max_depth=10.0),
            "overflow": save_segmenter(overflow, root / "overflow.ckpt", max_depth=10.0),
            "c10": save_segmenter(mobilenet_rgbd(width_mult=0.25, num_classes=10), root / "c10.ckpt", max_depth=10.0)}


TASKS = {"export_onnx": ["task=export_onnx", *SMALL, "task.frames=1", "task.random_shapes=[[1,60,80]]",
                         "task.trace_size=[60,80]"],
         "segmentation": ["task=segmentation", *SMALL, f"data.scenes=[{SCENE}]", "data.every_n=20"],
         "maps": [*MAPS, "labels=segmenter", "map.methods=[single_view]", "crf.iterations=0"]}


def assert_no_result(out: Path) -> None:
    """Nothing of a result: no report, no exported model, no maps, no temporary file."""
    left = sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                  if p.is_file() and not p.relative_to(out).as_posix().startswith(".hydra/"))
    assert set(left) <= {"config.yaml", "evaluate.log"}, left


@pytest.mark.parametrize("task", list(TASKS))
def test_nan_weights_are_the_checkpoints_fault(task, checkpoints, tmp_path):
    out = tmp_path / "out"
    result = run_main("evaluate.py", [*TASKS[task], f"ckpt_path={checkpoints['nan']}", f"output_dir={out}"])
    line = assert_user_error(result, str(checkpoints["nan"]), "holds NaN/inf weights",
                             "backbone.features.0.0.weight")
    assert "depth" not in line
    assert_no_result(out)


@pytest.mark.parametrize("task", list(TASKS))
def test_non_finite_logits_are_the_checkpoints_fault_not_a_frames(task, checkpoints, tmp_path):
    """Finite weights, finite input, NaN/inf output: the export is not 'passed' with a max diff of 0, and
    segmentation does not blame a depth image."""
    out = tmp_path / "out"
    result = run_main("evaluate.py", [*TASKS[task], f"ckpt_path={checkpoints['overflow']}", f"output_dir={out}"])
    line = assert_user_error(result, str(checkpoints["overflow"]), "the network gives NaN/inf logits", "overflow")
    assert "depth" not in line
    assert_no_result(out)


def test_a_10_class_checkpoint_under_maps_names_the_checkpoint(checkpoints, tmp_path):
    out = tmp_path / "out"
    result = run_main("evaluate.py", [*TASKS["maps"], f"ckpt_path={checkpoints['c10']}", f"output_dir={out}"])
    line = assert_user_error(result, f"{checkpoints['c10']}: is a model of 10 classes that records no class set")
    assert SCENE not in line
    assert_no_result(out)


# -- training that fails on its data ---------------------------------------------------------------------------------
def corrupt_copy(root: Path, bad_label: tuple[str, str]) -> Path:
    """The test scenes in ScanNet's layout under `root`, linked to the rendered synthetic scenes, with one label
    image (scene, frame) replaced by bytes that are no PNG."""
    from semmap.data.synthetic import generate_scenes
    from semmap.data.synthetic.generate import TSV_NAME, scene_names

    source = generate_scenes(None, TEST_SCENES, 60, 0, 0.03, False)
    root.mkdir(parents=True)
    (root / TSV_NAME).symlink_to(source / TSV_NAME)
    for scene in scene_names(TEST_SCENES):
        (root / scene).mkdir(parents=True)
        for sub in (source / scene).iterdir():
            if sub.name == "label-filt":
                (root / scene / sub.name).mkdir()
                for f in sub.iterdir():
                    (root / scene / sub.name / f.name).symlink_to(f)
            else:
                (root / scene / sub.name).symlink_to(sub)
    bad = root / bad_label[0] / "label-filt" / f"{bad_label[1]}.png"
    bad.unlink()
    bad.write_bytes(b"this is not a PNG")
    return bad


def test_training_that_fails_on_its_data_before_a_step_leaves_no_logs_or_checkpoints(tmp_path, synthetic):
    bad = corrupt_copy(tmp_path / "data", (SCENE, "3"))
    out = tmp_path / "run"
    result = run_main("train.py", ["data=scannet", f"data.root={tmp_path / 'data'}", "data.every_n=3",
                                   "data.image_size=[60,80]", "datamodule.crop_size=[48,48]",
                                   "datamodule.num_workers=0", "model.width_mult=0.25", "trainer.max_steps=2",
                                   "trainer.enable_progress_bar=false", f"output_dir={out}"])
    assert result.code == 2, result.stderr[-2000:]
    assert f"error: {bad}: label image does not decode" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (out / "tensorboard").exists() and not (out / "checkpoints").exists()
    assert not list(out.rglob("events.out.tfevents.*")) and not list(out.rglob("*.ckpt"))
    assert not (out / "report.json").exists()


def test_a_failed_run_removes_only_what_it_wrote(tmp_path):
    from semmap.tasks.train import remove_new, snapshot

    logs = tmp_path / "tensorboard"
    (logs / "old").mkdir(parents=True)
    (logs / "old" / "events.1").write_text("an earlier run's")
    before = snapshot([logs, tmp_path / "checkpoints"])
    (logs / "events.2").write_text("this run's")
    (logs / "new").mkdir()
    (logs / "new" / "events.3").write_text("this run's")
    (tmp_path / "checkpoints").mkdir()
    removed = remove_new([logs, tmp_path / "checkpoints"], before)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in removed) == [
        "checkpoints", "tensorboard/events.2", "tensorboard/new", "tensorboard/new/events.3"]
    assert (logs / "old" / "events.1").read_text() == "an earlier run's"


# -- maps: one run's complete set or nothing ---------------------------------------------------------------------
def killed_maps_run(args: list[str]) -> None:
    """In a forked child: task=maps, SIGKILLed half-way through its .bt file, after its other maps were written."""
    import semmap.mapping.export as export
    from semmap.utils.io import atomic_path

    def write_bt(path, vm):
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"half an octree")
            os.kill(os.getpid(), signal.SIGKILL)

    export.write_bt = write_bt
    run_main("evaluate.py", args)
    os._exit(0)  # not reached


def files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def test_a_maps_run_killed_while_it_writes_leaves_nothing_a_rerun_keeps(tmp_path, synthetic):
    out = tmp_path / "run"
    (out / "maps").mkdir(parents=True)
    (out / "maps" / "earlier.ply").write_text("a complete set of an earlier run")
    # a real process killed with SIGKILL (forked, so it needs no fresh imports)
    child = multiprocessing.get_context("fork").Process(
        target=killed_maps_run, args=([*MAPS, "map.methods=[single_view,bayes]", f"output_dir={out}"],))
    child.start()
    child.join(timeout=300)
    assert child.exitcode == -signal.SIGKILL
    # the killed run touched neither DIR/maps nor anything a reader globbing for map files would pick up
    assert files_under(out / "maps") == {"earlier.ply"}
    staging = [p for p in out.iterdir() if p.name.startswith(".maps.tmp-")]
    assert len(staging) == 1
    assert {"single_view.ply", "bayes_0.08.npz", "bayes_0.08.ply"} <= files_under(staging[0])
    half = [n for n in files_under(staging[0]) if n.startswith(".bayes_0.08.bt.")]
    assert len(half) == 1 and half[0].endswith(".tmp")  # not .bt: no map extension on a temporary name

    result = run_main("evaluate.py", [*MAPS, "map.methods=[bayes]", f"output_dir={out}"])
    assert result.code == 0, result.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert files_under(out / "maps") == {"bayes_0.08.npz", "bayes_0.08.ply", "bayes_0.08.bt", "bayes_0.08.ot"}
    assert report["map_files"] == ["maps/bayes_0.08.bt", "maps/bayes_0.08.npz", "maps/bayes_0.08.ot",
                                   "maps/bayes_0.08.ply"]
    assert report["per_scene"][SCENE]["methods"]["bayes_0.08"]["files"] == [
        "bayes_0.08.npz", "bayes_0.08.ply", "bayes_0.08.bt", "bayes_0.08.ot"]
    assert not [p for p in out.iterdir() if p.name.startswith(".maps")]  # the dead run's staging is gone
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_a_maps_run_that_fails_keeps_the_earlier_set(tmp_path):
    from semmap.utils.io import atomic_dir

    maps = tmp_path / "maps"
    with atomic_dir(maps) as staging:
        (staging / "a.ply").write_text("first")
    with pytest.raises(KeyboardInterrupt), atomic_dir(maps) as staging:
        (staging / "b.ply").write_text("second, interrupted")
        raise KeyboardInterrupt
    assert files_under(maps) == {"a.ply"} and sorted(p.name for p in tmp_path.iterdir()) == ["maps"]
    with atomic_dir(maps) as staging:
        (staging / "scene").mkdir()
        (staging / "scene" / "c.ply").write_text("third")
    assert files_under(maps) == {"scene/c.ply"} and sorted(p.name for p in tmp_path.iterdir()) == ["maps"]


def test_stale_staging_of_dead_runs_is_removed_and_live_ones_kept(tmp_path):
    from semmap.errors import DataError
    from semmap.utils.io import atomic_dir

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    (tmp_path / f".maps.tmp-{dead_pid}-abcd").mkdir()
    (tmp_path / f".maps.tmp-{dead_pid}-abcd" / "x.ply").write_text("killed")
    (tmp_path / f".maps.old-{dead_pid}-abcd").mkdir()
    (tmp_path / f".maps.tmp-{os.getppid()}-beef").mkdir()  # a live process (our parent): maybe writing now
    with atomic_dir(tmp_path / "maps") as staging:
        (staging / "y.ply").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".maps.tmp-{os.getppid()}-beef", "maps"]
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(DataError, match="file: exists and is not a folder"), atomic_dir(tmp_path / "file"):
        pass


# -- file modes --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_atomic_writes_follow_the_umask(umask, tmp_path):
    from semmap.mapping.export import write_ply
    from semmap.utils.io import atomic_dir, write_json_atomic, write_text_atomic

    previous = os.umask(umask)
    try:
        with atomic_dir(tmp_path / "maps") as staging:
            ply = write_ply(staging / "m.ply", torch.zeros(2, 3), torch.ones(2, dtype=torch.int64), torch.zeros(2, 3))
        paths = [write_json_atomic(tmp_path / "report.json", {"a": 1}), write_text_atomic(tmp_path / "r.md", "x"),
                 tmp_path / "maps" / ply.name]
        reference = tmp_path / "plain.txt"
        reference.write_text("an ordinary write")
    finally:
        os.umask(previous)
    assert reference.stat().st_mode & 0o777 == 0o666 & ~umask
    for path in paths:
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path
    assert (tmp_path / "maps").stat().st_mode & 0o777 == 0o777 & ~umask
