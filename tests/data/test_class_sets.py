"""Class sets: scannet20 (the default), nyu40, ade20k and a user's TSV; an ADE20K-layout fixture trains the
MobileNetV2-PSPNet on 150 classes, records its set, evaluates per class and exports to ONNX with 151 outputs."""

import json

import cv2
import numpy as np
import pytest
import torch

from semmap.class_sets import ADE20K, NYU40, SCANNET20, class_set, mapping, read_class_tsv
from semmap.errors import ConfigError, DataError

from conftest import SYNTHETIC_OVERRIDE
from helpers import run_main, write_ade20k


def test_built_in_sets_and_the_nyu_mapping():
    assert SCANNET20.num_classes == 21 and NYU40.num_classes == 41 and ADE20K.num_classes == 151
    assert ADE20K.names[1:4] == ("wall", "building", "sky") and ADE20K.names[150] == "flag"
    assert len(set(ADE20K.names)) == 151 and len(set(map(tuple, ADE20K.palette.tolist()))) == 151
    assert NYU40.names[22] == "ceiling" and NYU40.names[0] == SCANNET20.names[0] == "unlabelled"
    lut = mapping("nyu40", "scannet20")
    assert lut.shape == (41,) and SCANNET20.names[int(lut[14])] == "desk" and int(lut[22]) == 0  # ceiling: none
    for nyu, name in enumerate(NYU40.names):  # same names map to the same class
        if name in SCANNET20.names[1:]:
            assert SCANNET20.names[int(lut[nyu])] == name
    assert (NYU40.palette[14] == SCANNET20.palette[SCANNET20.names.index("desk")]).all()
    assert mapping("ade20k", "ade20k") is None
    with pytest.raises(ConfigError, match="predicts the ade20k classes but the data is labelled in scannet20"):
        mapping("ade20k", "scannet20")
    with pytest.raises(ConfigError, match="unknown class set 'coco'"):
        class_set("coco")


def test_a_users_tsv_of_classes(tmp_path):
    good = tmp_path / "mine.tsv"
    good.write_text("# id name r g b\n0\tnothing\t0\t0\t0\n1\tshelf\t10\t20\t30\n2\tbin\t200\t100\t0\n")
    mine = read_class_tsv(good)
    assert mine.names == ("unlabelled", "shelf", "bin") and mine.palette[2].tolist() == [200, 100, 0]
    assert mine.colorize(np.array([[2, 1]])).tolist() == [[[200, 100, 0], [10, 20, 30]]]
    for text, problem in (("1\tshelf\t1\t2\n", "line 1: expected 5 tab-separated fields"),
                          ("1\tshelf\t1\t2\t300\n", "line 1: ids are >= 0 and colours 0..255"),
                          ("1\ta\t1\t2\t3\n3\tb\t1\t2\t3\n", "class ids must run 1..K-1 without gaps"),
                          ("1\ta\t1\t2\t3\n1\tb\t1\t2\t3\n", "line 2: class id 1 listed twice")):
        bad = tmp_path / "bad.tsv"
        bad.write_text(text)
        with pytest.raises(DataError, match=f"bad.tsv: {problem}"):
            read_class_tsv(bad)
    with pytest.raises(DataError, match="absent.tsv: class file not found"):
        class_set("file", tmp_path / "absent.tsv")


def test_data_labelled_with_a_users_file_passes_the_class_check(tmp_path):
    """Replica's label map in classes=file ids: the dataset names "file", the run's set is file:mine.tsv."""
    from types import SimpleNamespace

    from semmap.class_sets import NYU40, check_data_classes
    from semmap.errors import ConfigError

    (tmp_path / "mine.tsv").write_text("1\tshelf\t10\t20\t30\n2\tbin\t200\t100\t0\n")
    mine = class_set("file", tmp_path / "mine.tsv")
    assert mine.name == "file:mine.tsv" and mine.kind == "file" and NYU40.kind == "nyu40"
    check_data_classes(SimpleNamespace(classes="file"), mine, "replica", "maps")
    with pytest.raises(ConfigError, match="data=replica is labelled in nyu40"):
        check_data_classes(SimpleNamespace(classes="nyu40"), mine, "replica", "maps")


def test_ade20k_layout_is_read_with_its_150_classes(tmp_path):
    from semmap.data.ade20k import ADE20KDataset

    write_ade20k(tmp_path, [(48, 64), (40, 72)])
    data = ADE20KDataset(tmp_path)
    assert data.scenes == ["training", "validation"] and len(data) == 8
    frame = data[1]
    assert frame.rgb.shape == (3, 40, 72) and float(frame.depth.abs().max()) == 0
    assert set(frame.label.unique().tolist()) == {0, 1, 4, 8, 20, 150}
    bad = tmp_path / "annotations" / "training" / "ADE_training_00000000.png"
    cv2.imwrite(str(bad), np.full((48, 64), 151, np.uint8))
    with pytest.raises(DataError, match="ADE_training_00000000.png: label value 151 is not an ADE20K class"):
        data[0]
    with pytest.raises(DataError, match="ADE20K has the scenes training, validation"):
        ADE20KDataset(tmp_path, scenes=["test"])


@pytest.mark.slow
def train_on_ade20k(experiment: str, root, out, steps: int, batch: int, *extra: str):
    """train.py experiment=... on the ADE20K-layout fixture for a few steps of 48x48 crops."""
    return run_main("train.py", [f"experiment={experiment}", f"data.root={root}", "datamodule.crop_size=[48,48]",
                                 "datamodule.num_workers=0", f"datamodule.batch_size={batch}",
                                 f"trainer.max_steps={steps}", f"trainer.val_check_interval={steps}",
                                 "trainer.enable_progress_bar=false", *extra, f"output_dir={out}"])


def test_pspnet_trains_on_ade20k_classes_and_exports_a_channel_per_class(tmp_path, seven_scenes):
    root = tmp_path / "ADEChallengeData2016"
    write_ade20k(root, [(64, 80), (56, 88)])
    out = tmp_path / "train"
    result = train_on_ade20k("pspnet_mbv2_ade20k", root, out, 4, 4, "module.log_images=1")
    assert result.code == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["model"]["num_classes"] == 151 and report["model"]["in_channels"] == 3
    assert report["splits"] == {"train": ["training"], "val": ["validation"], "test": ["validation"]}
    assert set(report["test"]["class_acc"]) == set(ADE20K.names[1:])  # per class, by ADE20K name
    ckpt = out / "checkpoints" / "last.ckpt"
    from semmap.models.checkpoint import checkpoint_classes, load_segmenter

    net, meta = load_segmenter(ckpt)
    assert meta["classes"]["name"] == "ade20k" and checkpoint_classes(meta) is ADE20K

    seg = tmp_path / "seg"
    result = run_main("evaluate.py", ["task=segmentation", f"ckpt_path={ckpt}", "data=ade20k", f"data.root={root}",
                                      "classes=ade20k", "task.split=test", "crf.iterations=0", "task.examples=1",
                                      f"output_dir={seg}"])
    assert result.code == 0, result.stderr[-3000:]
    confusion = json.loads((seg / "confusion.json").read_text())
    assert len(confusion["network"]) == 151 and confusion["classes"][150] == "flag"
    assert json.loads((seg / "report.json").read_text())["frames"] == 2

    # the same checkpoint on data of another class set: one line, no report
    wrong = run_main("evaluate.py", ["task=segmentation", f"ckpt_path={ckpt}", SYNTHETIC_OVERRIDE,
                                     f"output_dir={tmp_path / 'wrong'}"])
    assert wrong.code == 2 and "predicts the ade20k classes but the data is labelled in scannet20" in wrong.stderr
    assert not (tmp_path / "wrong" / "report.json").exists()

    # per-frame predictions in ADE20K's ids (the data's set, classes=ade20k), the network's argmax on each frame
    pred = tmp_path / "pred"
    result = run_main("evaluate.py", ["task=predict", f"ckpt_path={ckpt}", "data=ade20k", f"data.root={root}",
                                      "classes=ade20k", "task.split=test", "task.probs=true", "task.progress=false",
                                      "crf.iterations=0", f"output_dir={pred}"])
    assert result.code == 0, result.stderr[-3000:]
    manifest = json.loads((pred / "predict.json").read_text())
    assert manifest["classes"] == "ade20k" and manifest["num_classes"] == 151
    from semmap.data.ade20k import ADE20KDataset
    from semmap.labels.segmenter import segment_frame

    frames = ADE20KDataset(root, scenes=["validation"])
    assert len(frames) == 2
    for i in range(len(frames)):
        frame, record = frames[i], frames.records[i]
        label = cv2.imread(str(pred / record.scene / f"{record.frame_id}.png"), cv2.IMREAD_UNCHANGED)
        probs = np.load(pred / record.scene / f"{record.frame_id}.npy")
        assert probs.shape == (151, *label.shape) and label.min() >= 1 and label.max() <= 150
        expected = segment_frame(net, frame, max_depth=meta["max_depth"]).probs.argmax(0).numpy()
        assert (label == expected).all() and (label == probs.argmax(0)).all()
        assert (pred / "overlays" / record.scene / f"{record.frame_id}.jpg").stat().st_size > 300
    # without classes=ade20k the data's set is scannet20, which no mapping reaches from ADE20K: one line
    wrong = run_main("evaluate.py", ["task=predict", f"ckpt_path={ckpt}", "data=ade20k", f"data.root={root}",
                                     f"output_dir={tmp_path / 'wrong_pred'}"])
    assert wrong.code == 2 and "predicts the ade20k classes but the data is labelled in scannet20" in wrong.stderr

    # the paper's Table I on the ADE20K layout: the MobileNetV2-PSPNet beside PSPNet-50, on the same frames
    r50 = tmp_path / "r50"
    result = train_on_ade20k("pspnet50_ade20k", root, r50, 1, 2, "logger=csv")
    assert result.code == 0, result.stderr[-3000:]
    table = tmp_path / "table"
    result = run_main("evaluate.py", ["task=compare_models", f"ckpt_paths=[{ckpt},{r50 / 'checkpoints' / 'last.ckpt'}]",
                                      "data=ade20k", f"data.root={root}", "classes=ade20k", "task.split=test",
                                      f"output_dir={table}"])
    assert result.code == 0, result.stderr[-3000:]
    rows = json.loads((table / "report.json").read_text())["models"]
    assert [r["arch"] for r in rows] == ["pspnet_mobilenet_v2", "pspnet_resnet50"]
    assert all(0 <= r["pixel_acc"] <= 1 and 0 <= r["miou"] <= 1 and r["ms_per_image"] > 0 for r in rows)
    assert rows[1]["size_mb"] > 5 * rows[0]["size_mb"] and rows[1]["ms_per_image"] > rows[0]["ms_per_image"]
    assert "| Model name | Pixel Acc.(%) | Mean IoU(%) |" in (table / "report.md").read_text()

    onnx = tmp_path / "onnx"
    result = run_main("evaluate.py", ["task=export_onnx", f"ckpt_path={ckpt}", "data=frames",
                                      f"data.root={seven_scenes.root}", "data.image_size=[60,80]", "task.frames=1",
                                      "task.random_shapes=[[1,64,80]]", "task.trace_size=[64,80]",
                                      "task.max_abs_diff=3e-4", f"output_dir={onnx}"])
    assert result.code == 0, result.stderr[-3000:]
    exported = json.loads((onnx / "report.json").read_text())
    assert exported["passed"] and exported["classes"] == "ade20k" and exported["output_channels"] == 151
    import onnxruntime

    session = onnxruntime.InferenceSession(str(onnx / "model.onnx"), providers=["CPUExecutionProvider"])
    logits = session.run(None, {session.get_inputs()[0].name: np.zeros((1, 4, 64, 80), np.float32)})[0]
    assert logits.shape == (1, 151, 64, 80)
    assert torch.equal(torch.from_numpy(logits).argmax(1) == 0, torch.zeros(1, 64, 80, dtype=torch.bool))


def test_a_nyu40_checkpoint_labels_scannet20_data_through_the_mapping(tmp_path, synthetic):
    from semmap.labels.segmenter import SegmenterLabels, mapped_probabilities
    from semmap.models import mobilenet_rgbd, save_segmenter

    probs = torch.zeros(41, 1, 3)
    probs[14, 0, 0], probs[22, 0, 0] = 0.6, 0.4  # desk and ceiling (no scannet20 class): desk takes all
    probs[22, 0, 1] = 1.0  # only ceiling: uniform over the 20 classes
    probs[1, 0, 2], probs[2, 0, 2] = 0.25, 0.75
    mapped = mapped_probabilities(probs, mapping("nyu40", "scannet20"), 21)
    desk = SCANNET20.names.index("desk")
    assert mapped.shape == (21, 1, 3) and torch.allclose(mapped.sum(0), torch.ones(1, 3))
    assert float(mapped[desk, 0, 0]) == pytest.approx(1.0) and float(mapped[0].abs().max()) == 0
    assert torch.allclose(mapped[1:, 0, 1], torch.full((20,), 0.05)) and float(mapped[2, 0, 2]) == 0.75

    torch.manual_seed(0)
    ckpt = save_segmenter(mobilenet_rgbd(width_mult=0.25, num_classes=41), tmp_path / "nyu.ckpt", max_depth=10.0,
                          classes=NYU40.record())
    source = SegmenterLabels(str(ckpt))
    pred = source(synthetic[0])
    assert pred.probs.shape == (21, 480, 640) and torch.allclose(pred.probs.sum(0), torch.ones(480, 640), atol=1e-5)
    out = tmp_path / "seg"
    result = run_main("evaluate.py", ["task=segmentation", f"ckpt_path={ckpt}", SYNTHETIC_OVERRIDE, "data.every_n=60",
                                      "data.image_size=[60,80]", "crf.iterations=0", "task.examples=1",
                                      f"output_dir={out}"])
    assert result.code == 0, result.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["classes"] == "scannet20" and report["checkpoint_classes"] == "nyu40"
    assert set(report["class_acc"]) == set(SCANNET20.names[1:])
