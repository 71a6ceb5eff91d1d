"""evaluate.py task=inspect end to end, and how the entry points treat user mistakes."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, shared_path
from helpers import EntryResult, run_main


def evaluate(*overrides: str) -> subprocess.CompletedProcess:
    """evaluate.py in a fresh process, as a user runs it."""
    return subprocess.run([sys.executable, str(REPO / "evaluate.py"), *overrides], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def inspect(*overrides: str) -> EntryResult:
    """evaluate.py task=inspect in this process (helpers.run_main): the same exit status, stdout and stderr, without
    a fresh process importing torch and Lightning again for each run."""
    return run_main("evaluate.py", ["task=inspect", *overrides])


def test_inspect_real_frames(tmp_path):
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    run = inspect("data=frames", f"data.root={root}", "task.sheet_frames=3", f"output_dir={tmp_path}")
    assert run.code == 0, run.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["scenes"] == 1 and report["frames"] == 50 and report["skipped"] == {}
    assert report["image_size"] == [480, 640]
    # reference: the raw PNGs read directly (millimetres; 0 and 7-Scenes' 65535 = no reading)
    raw = np.concatenate([cv2.imread(str(p), cv2.IMREAD_UNCHANGED).ravel() for p in sorted(root.glob("*.depth.png"))])
    assert (raw == 65535).any()  # these files do hold the invalid marker, which must not count as 65.5 m
    valid = raw[(raw > 0) & (raw < 65535)] / 1000.0
    assert report["depth_m"]["min"] == pytest.approx(valid.min(), abs=1e-6)
    assert report["depth_m"]["max"] == pytest.approx(valid.max(), abs=1e-6)
    assert report["depth_m"]["median"] == pytest.approx(np.median(valid), abs=0.001)
    assert report["depth_m"]["valid_fraction"] == pytest.approx(valid.size / raw.size)
    assert report["labelled_frames"] == 0 and sum(report["class_pixels"].values()) == 0
    assert (tmp_path / "contact_sheet.png").stat().st_size > 10_000
    assert "data:" in (tmp_path / "config.yaml").read_text()  # the resolved config is saved
    assert "50 usable frame(s)" in run.stdout


def test_inspect_scannet_counts_skips_and_classes(tmp_path, scannet_root):
    run = inspect("data=scannet", f"data.root={scannet_root}", f"output_dir={tmp_path}")
    assert run.code == 0, run.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["frames"] == 3 and report["skipped"] == {"invalid_pose": 1}
    assert sum(report["class_pixels"].values()) == 3 * 480 * 640
    assert report["class_pixels"]["wall"] > 0 and report["class_pixels"]["chair"] > 0
    assert set(report["class_pixels"]) >= {"unlabelled", "wall", "otherfurniture"}


def test_inspect_counts_pixels_in_the_datas_own_class_set(tmp_path, scannet_root, ade20k_root):
    """ScanNet data read as nyu40 (its TSV's nyu40id column), and ADE20K in its 150 classes: the same pixels,
    counted by the names of the set the labels are in."""
    runs = {}
    for name, overrides in (("scannet20", []), ("nyu40", ["classes=nyu40"])):
        run = inspect("data=scannet", f"data.root={scannet_root}", *overrides,
                       f"output_dir={tmp_path / name}")
        assert run.code == 0, run.stderr
        runs[name] = json.loads((tmp_path / name / "report.json").read_text())
    assert runs["nyu40"]["classes"] == "nyu40" and len(runs["nyu40"]["class_pixels"]) == 41
    assert sum(runs["nyu40"]["class_pixels"].values()) == sum(runs["scannet20"]["class_pixels"].values())
    assert runs["nyu40"]["class_pixels"]["wall"] == runs["scannet20"]["class_pixels"]["wall"]
    run = inspect("data=ade20k", f"data.root={ade20k_root}", f"output_dir={tmp_path / 'ade'}")
    assert run.code == 0, run.stderr
    ade = json.loads((tmp_path / "ade" / "report.json").read_text())
    assert ade["classes"] == "ade20k" and len(ade["class_pixels"]) == 151 and "flag" in ade["class_pixels"]
    sizes = ade.get("image_sizes") or {"x".join(map(str, ade["image_size"])): ade["frames"]}
    pixels = sum(int(h) * int(w) * n for (h, w), n in ((k.split("x"), n) for k, n in sizes.items()))
    assert sum(ade["class_pixels"].values()) == pixels  # every pixel of every image, 0 = other included


def test_inspect_selected_scenes(tmp_path, scannet_root):
    run = inspect("data=scannet", f"data.root={scannet_root}", "data.scenes=[scene0000_00]",
                   f"output_dir={tmp_path}")
    assert run.code == 0, run.stderr
    assert json.loads((tmp_path / "report.json").read_text())["scene_names"] == ["scene0000_00"]


@pytest.mark.parametrize(
    "overrides, message, fresh_process",
    [
        # in this process: a fresh one spends ~10 s importing Lightning (the task's seeding) before the root check
        (["data=frames", "data.root=/no/such/folder"], "error: /no/such/folder: frames root not found", False),
        (["data=scannet"], "error: data.root must be set", True),
        (["data=frames", "data.every_n=0", f"data.root={shared_path('7scenes_tsdf_fusion_python', 'data')}"],
         "error: data.every_n=0: must be an integer >= 1", True),
        (["no_such_key=1"], "Could not override 'no_such_key'", True),
        (["data=no_such_dataset"], "no_such_dataset", True),
    ],
)
def test_user_errors_exit_2_without_traceback(tmp_path, overrides, message, fresh_process):
    if fresh_process:
        ran = evaluate("task=inspect", *overrides, f"output_dir={tmp_path / 'out'}")
        run = EntryResult(ran.returncode, ran.stdout, ran.stderr)
    else:
        run = inspect(*overrides, f"output_dir={tmp_path / 'out'}")
    assert run.code == 2, (run.stdout, run.stderr)
    assert message in run.stderr
    assert "Traceback" not in run.stderr
    assert not (tmp_path / "out" / "report.json").exists()


def test_default_output_dir_is_dated(tmp_path):
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    run = subprocess.run([sys.executable, str(REPO / "evaluate.py"), "task=inspect", "data=frames",
                          f"data.root={root}", "data.every_n=25", "task.sheet_frames=1", "--cfg", "job",
                          "--resolve"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    line = next(line for line in run.stdout.splitlines() if line.startswith("output_dir:"))
    parts = Path(line.split(":", 1)[1].strip()).parts
    assert parts[:2] == ("outputs", "inspect") and len(parts) == 4  # outputs/<task>/<date>/<time>
    assert len(parts[2]) == 10 and parts[2][4] == "-" and len(parts[3]) == 8


def test_train_default_output_dir_is_by_task():
    run = subprocess.run([sys.executable, str(REPO / "train.py"), "--cfg", "job", "--resolve"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    line = next(line for line in run.stdout.splitlines() if line.startswith("output_dir:"))
    assert Path(line.split(":", 1)[1].strip()).parts[:2] == ("outputs", "train")


def test_ids_outside_the_class_set_are_counted_apart():
    """A frame labelled with ids beyond the set's: counted as outside the set, not dropped or folded in."""
    from collections import Counter
    from types import SimpleNamespace

    import torch

    from semmap.data.inspect import summarize

    label = torch.tensor([[1, 2, 2, 7], [0, 9, 1, 1]])
    frame = SimpleNamespace(height=2, width=4, scene="s", depth=torch.ones(2, 4), label=label)
    dataset = type("Fake", (), {"name": "fake", "skipped": Counter(), "__len__": lambda self: 1,
                                "__iter__": lambda self: iter([frame])})()
    report = summarize(dataset, progress=False, names=("unlabelled", "a", "b", "c"))
    assert report["class_pixels"] == {"unlabelled": 1, "a": 3, "b": 2, "c": 0}
    assert report["pixels_outside_class_set"] == 2
