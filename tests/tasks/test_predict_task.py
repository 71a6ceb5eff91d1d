"""task=predict: per-frame predictions in the layout labels=files reads, resumable, and the same maps as
labels=segmenter on the same frames."""

import json

import numpy as np
import pytest
import torch

from semmap.models import mobilenet_rgbd, save_segmenter
from semmap.utils.io import read_label_png

from conftest import SYNTHETIC_OVERRIDE
from helpers import run_main

SCENE = "scene0001_00"
DATA = [SYNTHETIC_OVERRIDE, "data.image_size=[60,80]", "data.every_n=15", f"task.scenes=[{SCENE}]"]
MAPS = ["task=maps", *DATA, "map.methods=[single_view,bayes]", "map.resolutions=[0.08]", "task.figures=false",
        "task.progress=false", "task.threads=1", "crf.iterations=1"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(3)
    splits = {"train": ["scene0000_00"], "val": [SCENE], "test": ["scene0002_00"]}
    return save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path_factory.mktemp("ckpt") / "net.ckpt",
                          max_depth=10.0, splits=splits)


def predict(checkpoint, out, *extra):
    return run_main("evaluate.py", ["task=predict", f"ckpt_path={checkpoint}", *DATA, "task.progress=false",
                                    "task.threads=1", f"output_dir={out}", *extra])


def test_predictions_are_written_resumed_and_refused_when_settings_change(checkpoint, tmp_path, synthetic):
    out = tmp_path / "pred"
    result = predict(checkpoint, out, "crf.iterations=1", "task.probs=true")
    assert result.code == 0, result.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    frames = synthetic.select_scenes([SCENE])
    ids = [r.frame_id for r in frames.records[::15]]
    assert report["frames"] == report["written"] == len(ids) >= 3 and report["skipped"] == 0
    assert report["crf_iterations"] == 1 and report["crf"] == "FastDenseCRF" and len(report["checkpoint_sha256"]) == 64
    assert sorted(p.stem for p in (out / SCENE).glob("*.png")) == sorted(ids)
    for frame_id in ids:
        label = read_label_png(out / SCENE / f"{frame_id}.png", (60, 80))
        probs = np.load(out / SCENE / f"{frame_id}.npy")
        assert probs.shape == (21, 60, 80) and probs.dtype == np.float32
        assert np.allclose(probs.sum(0), 1, atol=1e-4) and (label == probs.argmax(0)).all() and label.min() >= 1
        assert (out / "overlays" / SCENE / f"{frame_id}.jpg").stat().st_size > 500
    assert f"labels=files labels.path={out}" in result.stdout

    # resumable: a rerun writes nothing new; a frame whose file is gone is written again, the same
    first = (out / SCENE / f"{ids[1]}.png").read_bytes()
    again = predict(checkpoint, out, "crf.iterations=1", "task.probs=true")
    assert again.code == 0 and json.loads((out / "report.json").read_text())["skipped"] == len(ids)
    (out / SCENE / f"{ids[1]}.png").unlink()
    again = predict(checkpoint, out, "crf.iterations=1", "task.probs=true")
    report = json.loads((out / "report.json").read_text())
    assert report["written"] == 1 and report["resumed"] and (out / SCENE / f"{ids[1]}.png").read_bytes() == first

    # other settings into the same folder: one line naming what differs, and nothing touched
    def written():  # the predictions, predict.json and config.yaml (.hydra/ and the log record every run's request)
        return {p: p.stat().st_mtime_ns for p in out.rglob("*") if ".hydra" not in p.parts and p.suffix != ".log"}

    before = written()
    other = predict(checkpoint, out, "crf.iterations=2", "task.probs=true")
    assert other.code != 0 and "Traceback" not in other.stderr
    assert "crf_iterations" in other.stderr and str(out) in other.stderr and "new output_dir" in other.stderr
    assert written() == before and len(before) > 3 * len(ids)
    missing = run_main("evaluate.py", ["task=predict", *DATA, f"output_dir={tmp_path / 'none'}"])
    assert missing.code != 0 and "task=predict needs it" in missing.stderr and not (tmp_path / "none").exists()


@pytest.mark.slow
def test_labels_files_of_the_predictions_give_the_segmenters_maps(checkpoint, tmp_path):
    from semmap.mapping.export import load_npz

    pred = tmp_path / "pred"
    assert predict(checkpoint, pred, "crf.iterations=1", "task.probs=true", "task.overlays=false").code == 0
    runs = {}
    for name, labels in (("segmenter", ["labels=segmenter", f"ckpt_path={checkpoint}"]),
                         ("files", ["labels=files", f"labels.path={pred}"])):
        result = run_main("evaluate.py", [*MAPS, *labels, f"output_dir={tmp_path / name}"])
        assert result.code == 0, result.stderr[-2000:]
        runs[name] = json.loads((tmp_path / name / "report.json").read_text())["methods"]
    for method in ("single_view", "bayes_0.08"):
        for key in ("overall_acc", "mean_class_acc", "miou", "acc_3d"):
            assert runs["files"][method][key] == runs["segmenter"][method][key], (method, key)
    a, b = (load_npz(tmp_path / name / "maps" / "bayes_0.08.npz") for name in ("segmenter", "files"))
    assert torch.equal(a.keys(), b.keys()) and torch.equal(a.logodds, b.logodds)
    assert torch.equal(a.elements().labels, b.elements().labels)
    assert torch.allclose(a.elements().probs, b.elements().probs, atol=1e-6)

    # the class-id PNGs alone: the same labels per pixel, so the same single-view map accuracy
    png_only = tmp_path / "png"
    assert predict(checkpoint, png_only, "crf.iterations=1", "task.overlays=false").code == 0
    assert not list(png_only.rglob("*.npy"))
    result = run_main("evaluate.py", [*MAPS, "labels=files", f"labels.path={png_only}", "map.methods=[single_view]",
                                      f"output_dir={tmp_path / 'png_maps'}"])
    assert result.code == 0, result.stderr[-2000:]
    single = json.loads((tmp_path / "png_maps" / "report.json").read_text())["methods"]["single_view"]
    assert single["overall_acc"] == runs["segmenter"]["single_view"]["overall_acc"]
