"""Training through the shipped configs: loss goes down, beats chance on held-out frames, resume, DDP, tasks."""

import json
import math
from pathlib import Path

import pytest
import torch

from conftest import SYNTHETIC_OVERRIDE
from helpers import compose_cfg, run_cli, run_main
from semmap.classes import NUM_CLASSES
from semmap.errors import ConfigError, DataError
from semmap.lit.losses import inverse_frequency_weights, weighted_cross_entropy
from semmap.models import load_segmenter, mobilenet_rgbd

# Small and quick: every 3rd frame (20 per scene), frames at 120x160, 96x96 crops, batch 8.
SMALL = [SYNTHETIC_OVERRIDE, "data.every_n=3", "data.image_size=[120,160]", "datamodule.crop_size=[96,96]", "datamodule.num_workers=0",
         "module.log_images=2", "trainer.enable_progress_bar=false"]


def train(overrides: list[str], output_dir: Path) -> dict:
    from semmap.tasks.train import run

    output_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    return run(compose_cfg("train", [*SMALL, *overrides], output_dir), output_dir)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, synthetic):
    """30 steps, then resumed from last.ckpt at step 30 for 30 more (LR schedule over 60 steps throughout)."""
    root = tmp_path_factory.mktemp("train")
    # square-root class weights: at 60 steps inverse-frequency weights left the test room near chance on some
    # machines (9-10% overall); with these it read 58.4 / 20.6% (mIoU 11.3%), far above the floors below
    common = ["model.width_mult=0.25", "trainer.val_check_interval=30", "scheduler.total_iters=60", "optimizer.lr=0.005",
              "module.class_weight_power=0.5"]
    first = train([*common, "trainer.max_steps=30", "task.test=false"], root / "first")
    last = root / "first" / "checkpoints" / "last.ckpt"
    saved = torch.load(last, weights_only=True)
    resumed = train([*common, "trainer.max_steps=60", f"ckpt_path={last}"], root / "resumed")
    return {"first": first, "resumed": resumed, "saved": saved, "root": root}


@pytest.mark.slow
def test_ckpt_path_last_resumes_in_the_run_folder_and_its_curves_continue(tmp_path, synthetic):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from semmap.errors import ConfigError

    run_dir = tmp_path / "run"
    common = ["model.width_mult=0.25", "trainer.val_check_interval=8", "trainer.log_every_n_steps=1", "task.test=false"]
    with pytest.raises(ConfigError, match=r"ckpt_path=last resumes .*run/checkpoints/last.ckpt, which does not exist"):
        train([*common, "trainer.max_steps=8", "ckpt_path=last"], run_dir)
    train([*common, "trainer.max_steps=8"], run_dir)
    report = train([*common, "trainer.max_steps=16", "ckpt_path=last"], run_dir)
    assert report["resumed_from"] == str(run_dir / "checkpoints" / "last.ckpt") and report["global_step"] == 16
    assert torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 16
    events = EventAccumulator(str(run_dir / "tensorboard")).Reload()
    steps = [e.step for e in events.Scalars("train/loss")]
    assert min(steps) < 8 <= max(steps) and max(steps) >= 14 and len(steps) == len(set(steps))  # one curve, on


@pytest.mark.slow
def test_training_lowers_the_loss_and_beats_chance_on_held_out_frames(trained):
    report = trained["resumed"]
    assert report["train_loss_last"] < 0.8 * trained["first"]["train_loss_first"]
    test = report["test"]  # the held-out test scene, at full frame size
    assert report["splits"]["test"] == ["scene0004_00"] and "scene0004_00" not in report["splits"]["train"]
    present = [v for v in test["class_acc"].values() if v is not None]
    chance = 1 / (NUM_CLASSES - 1)  # a uniform guess among the 20 classes
    assert test["mean_class_acc"] > 2 * chance, test
    assert test["overall_acc"] > 2 * chance and test["miou"] > chance / 2
    assert len(present) >= 5


# The demo's recipe (experiment=mobilenet_rgbd_w05) for 60 steps on the SMALL frames of three training rooms,
# tested on the held-out room. Measured (seed 0, crops cut before resizing): 60.8% overall / 26.7% per class at
# 60 steps, 48.8 / 26.8 at 120 (with the whole frame resized first: 42.8 / 19.1 at 60, 42.8 / 19.4 at 120; the
# curve is flat past 60 steps at this size). The floors keep at least 7 points of margin below the lowest of
# those; per class that is still 2.4x the 5% of a uniform guess among the 20 classes.
DEMO_RECIPE_FLOOR = {"overall_acc": 0.30, "mean_class_acc": 0.12}


@pytest.mark.slow
def test_a_short_training_with_the_demo_recipe_beats_the_accuracy_floor(tmp_path, synthetic):
    report = train(["experiment=mobilenet_rgbd_w05", "trainer.max_steps=60", "trainer.val_check_interval=60",
                    "datamodule.eval_every_n=1"], tmp_path)
    assert report["splits"]["test"] == ["scene0004_00"] and report["global_step"] == 60
    for key, floor in DEMO_RECIPE_FLOOR.items():
        assert report["test"][key] > floor, (key, report["test"])


@pytest.mark.slow
def test_resume_continues_at_the_same_step_with_the_optimizer_state(trained):
    saved = trained["saved"]
    assert saved["global_step"] == 30
    resumed_last = torch.load(trained["root"] / "resumed" / "checkpoints" / "last.ckpt", weights_only=True)
    assert resumed_last["global_step"] == 60
    assert trained["resumed"]["resumed_from"].endswith("last.ckpt")
    # Adam's per-parameter step counters continue from 30, not from 0
    steps_saved = {float(s["step"]) for s in saved["optimizer_states"][0]["state"].values()}
    steps_resumed = {float(s["step"]) for s in resumed_last["optimizer_states"][0]["state"].values()}
    assert steps_saved == {30.0} and steps_resumed == {60.0}
    assert saved["lr_schedulers"][0]["last_epoch"] == 30 and resumed_last["lr_schedulers"][0]["last_epoch"] == 60
    assert resumed_last["lr_schedulers"][0]["_last_lr"][0] == pytest.approx(0.0, abs=1e-9)  # poly reached its end
    lr_30 = 0.005 * (1 - 30 / 60) ** 0.9
    assert saved["lr_schedulers"][0]["_last_lr"][0] == pytest.approx(lr_30, rel=1e-6)


@pytest.mark.slow
def test_checkpoints_tensorboard_and_metadata(trained):
    run_dir = trained["root"] / "resumed"
    best = trained["resumed"]["best_checkpoint"]
    assert best and Path(best).is_file() and Path(best).name.startswith("best-step")
    net, meta = load_segmenter(best)
    assert meta["arch"] == "mobilenet_rgbd" and meta["kwargs"]["width_mult"] == 0.25
    assert meta["max_depth"] == 10.0 and meta["image_size"] == [120, 160] and meta["splits"]["val"] == ["scene0003_00"]
    assert not net.training
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard")).Reload()
    scalars = set(events.Tags()["scalars"])
    assert {"train/loss", "val/mean_class_acc", "val/overall_acc", "val/miou", "val/loss"} <= scalars
    assert any(t.startswith("val/iou/") for t in scalars) and any(t.startswith("lr-") for t in scalars)
    image = events.Images("val/rgb_depth_truth_prediction")[-1]
    assert image.width == 4 * 160 and image.height == 2 * 120  # 2 frames: rgb | depth | truth | prediction


@pytest.mark.slow
def test_segmentation_and_export_tasks_on_the_trained_checkpoint(trained, tmp_path, seven_scenes):
    from semmap.tasks import export_onnx, segmentation

    best = trained["resumed"]["best_checkpoint"]
    overrides = ["task=segmentation", f"ckpt_path={best}", SYNTHETIC_OVERRIDE, "data.every_n=3", "data.image_size=[120,160]",
                 "task.split=test", "task.examples=2", "task.refine=null"]
    cfg = compose_cfg("evaluate", overrides, tmp_path / "seg")
    (tmp_path / "seg").mkdir()
    report = segmentation.run(cfg, tmp_path / "seg")
    saved = json.loads((tmp_path / "seg" / "report.json").read_text())
    for key in ("overall_acc", "mean_class_acc", "miou", "class_acc", "class_iou", "frames", "ms_per_frame",
                "params", "model_mb"):
        assert key in saved, key
    assert saved["frames"] == 12 and saved["scenes"] == ["scene0004_00"] and set(saved["class_acc"]) >= {"wall", "floor"}
    # the same frames through the training loop's test step gave the same numbers (at 120x160 both)
    assert saved["mean_class_acc"] == pytest.approx(trained["resumed"]["test"]["mean_class_acc"], abs=2e-3)
    assert (tmp_path / "seg" / "report.html").read_text().count("<tr>") > 5
    assert (tmp_path / "seg" / "examples.png").stat().st_size > 10000 and (tmp_path / "seg" / "report.md").is_file()
    # the confusion matrix behind the figures: counts whose metrics are the report's
    from semmap.evaluation.segmentation import summary_block

    confusion = json.loads((tmp_path / "seg" / "confusion.json").read_text())
    cm = torch.tensor(confusion["network"])
    assert cm.shape == (21, 21) and confusion["classes"][1:3] == ["wall", "floor"] and "refined" not in confusion
    assert int(cm[0].sum()) == 0 and int(cm.sum()) > 12 * 1000  # unlabelled truth is not counted
    block = summary_block(cm)
    assert block["overall_acc"] == pytest.approx(saved["overall_acc"]) and block["miou"] == pytest.approx(saved["miou"])
    assert saved["confusion"] == "confusion.json" and (tmp_path / "seg" / saved["confusion_figure"]).stat().st_size > 5000
    assert "confusion.png" in (tmp_path / "seg" / "report.md").read_text()
    assert report["params"] == sum(p.numel() for p in mobilenet_rgbd(width_mult=0.25).parameters())

    frames_root = str(seven_scenes.root)
    # On VGA frames PyTorch's own float32 run is up to ~1e-4 from the exact (float64) logits, so the task's 1e-4
    # cannot be promised for every net: judge ONNX against what float32 itself reaches on the same inputs.
    cfg = compose_cfg("evaluate", ["task=export_onnx", f"ckpt_path={best}", "data=frames", f"data.root={frames_root}",
                                   "task.frames=3", "task.random_shapes=[[2,120,160],[1,97,131]]",
                                   "task.max_abs_diff=3e-4"], tmp_path / "onnx")
    (tmp_path / "onnx").mkdir()
    export_onnx.run(cfg, tmp_path / "onnx")
    onnx_report = json.loads((tmp_path / "onnx" / "report.json").read_text())
    for check in ("random", "frames"):
        c = onnx_report[check]
        assert c["max_abs_diff"] <= max(1e-4, 1.5 * c["torch_float32_vs_float64"]), check
    assert onnx_report["onnx_argmax_agreement"] >= 0.999
    assert onnx_report["passed"] and onnx_report["reference"] == "pytorch float64"
    # against PyTorch's own float32 run: float32 round-off only (a few 1e-5 relative to the logits)
    assert onnx_report["float32_max_abs_diff"] < 1e-3 and onnx_report["float32_argmax_agreement"] >= 0.999
    assert onnx_report["dims"]["rgbd"] == ["batch", 4, "height", "width"]
    assert len(onnx_report["frames"]["frames"]) == 3 and onnx_report["frames"]["per_input"][0]["shape"] == [1, 4, 480, 640]


def test_class_weights_are_inverse_frequency_and_finite():
    freq = torch.zeros(21)
    freq[1], freq[2], freq[7] = 0.6, 0.3, 0.1  # all other classes absent from the training split
    w = inverse_frequency_weights(freq)
    assert torch.isfinite(w).all() and w[0] == 0 and (w[[3, 4, 20]] == 0).all()
    assert w[2] / w[1] == pytest.approx(2.0) and w[7] / w[1] == pytest.approx(6.0)
    assert float(w[[1, 2, 7]].mean()) == pytest.approx(1.0)
    assert torch.equal(inverse_frequency_weights(torch.zeros(21)), torch.zeros(21))


def test_weighted_loss_matches_torch_and_ignores_unlabelled():
    g = torch.Generator().manual_seed(0)
    logits, label = torch.randn(2, 21, 8, 8, generator=g), torch.randint(0, 21, (2, 8, 8), generator=g)
    w = torch.rand(21, generator=g)
    expected = torch.nn.functional.cross_entropy(logits, label, weight=w, ignore_index=0)
    assert weighted_cross_entropy(logits, label, w) == pytest.approx(float(expected), rel=1e-5)
    changed = logits.clone()
    changed[label[:, None].expand_as(logits) == 0] += 100.0  # unlabelled pixels do not matter
    assert weighted_cross_entropy(changed, label, w) == pytest.approx(float(expected), rel=1e-5)
    assert weighted_cross_entropy(logits, torch.zeros_like(label), w) == 0  # nothing labelled: 0, not NaN


def test_every_experiment_composes_and_builds(tmp_path):
    from hydra.utils import instantiate

    for name in ("mobilenet_rgbd_w1", "mobilenet_rgbd_w05", "mobilenet_rgbd_w05_paper", "mobilenet_rgbd_w05_long",
                 "mobilenet_rgbd_w1_long", "pspnet_mbv2", "pspnet50"):
        cfg = compose_cfg("train", [f"experiment={name}"], tmp_path)
        net = instantiate(cfg.model)
        assert net.num_classes == cfg.num_classes == NUM_CLASSES
        total = cfg.scheduler.get("total_iters", cfg.scheduler.get("total_steps"))  # poly / one-cycle
        assert total == cfg.trainer.max_steps and cfg.optimizer._partial_
        assert cfg.datamodule.max_depth == cfg.data.max_depth
    cfg = compose_cfg("train", ["hparams_search=random_lr_wd", "search.trial=4"], tmp_path)
    assert 1e-4 <= cfg.optimizer.lr <= 1e-2 and 1e-6 <= cfg.optimizer.weight_decay <= 1e-3
    other = compose_cfg("train", ["hparams_search=random_lr_wd", "search.trial=5"], tmp_path)
    assert other.optimizer.lr != cfg.optimizer.lr


def test_resuming_another_architecture_is_a_clear_error(tmp_path):
    from semmap.models import save_segmenter
    from semmap.tasks.train import check_resume

    path = save_segmenter(mobilenet_rgbd(width_mult=1.0), tmp_path / "w1.ckpt", max_depth=10.0)
    with pytest.raises(DataError, match="w1.ckpt: holds mobilenet_rgbd .*width_mult': 1.0.*config builds"):
        check_resume(path, mobilenet_rgbd(width_mult=0.5))
    with pytest.raises(DataError, match="checkpoint not found"):
        check_resume(tmp_path / "absent.ckpt", mobilenet_rgbd(width_mult=0.5))


def test_module_refuses_a_class_count_other_than_its_class_sets():
    from semmap.lit.segmentation import SegmentationModule

    with pytest.raises(ConfigError, match="num_classes=14, but the class set scannet20 has 21 ids"):
        SegmentationModule(mobilenet_rgbd(num_classes=14), torch.optim.Adam, num_classes=14)
    with pytest.raises(ConfigError, match="predicts 14 classes"):
        SegmentationModule(mobilenet_rgbd(num_classes=14), torch.optim.Adam)
    module = SegmentationModule(mobilenet_rgbd(num_classes=41), torch.optim.Adam, num_classes=41, classes="nyu40")
    assert module.classes.names[22] == "ceiling" and module.checkpoint_meta()["classes"]["name"] == "nyu40"


@pytest.mark.slow
def test_ddp_two_processes_on_cpu(tmp_path, synthetic):
    out = tmp_path / "ddp"
    result = run_cli("train.py", [*SMALL, "data.every_n=6", "trainer.devices=2", "trainer.strategy=ddp",
                                  "trainer.max_steps=4", "trainer.val_check_interval=4", "datamodule.batch_size=4",
                                  "trainer.limit_val_batches=2", "task.test=false", f"output_dir={out}"])
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["global_step"] == 4
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 4
    assert "Starting with 2 processes" in result.stderr + result.stdout


def test_cli_errors_are_one_line(tmp_path):
    result = run_main("evaluate.py", ["task=segmentation", f"ckpt_path={tmp_path / 'absent.ckpt'}",
                                      f"output_dir={tmp_path / 'o'}"])
    assert result.code == 2
    assert result.stderr.strip().splitlines()[-1] == f"error: {tmp_path / 'absent.ckpt'}: checkpoint not found"
    from semmap.tasks import export_onnx

    cfg = compose_cfg("evaluate", ["task=export_onnx"], tmp_path / "o")
    with pytest.raises(ConfigError, match="ckpt_path must be set"):
        export_onnx.run(cfg, tmp_path / "o")


@pytest.fixture(scope="module")
def rgb_uneven(tmp_path_factory, synthetic):
    """An RGB model on the RGB-D batches, 3 steps with validation every 2 steps (3 is not a multiple of 2)."""
    out = tmp_path_factory.mktemp("rgb_uneven")
    report = train(["data.every_n=6", "model.in_channels=3", "model.width_mult=0.25", "trainer.max_steps=3",
                    "trainer.val_check_interval=2", "datamodule.batch_size=4", "trainer.limit_val_batches=2",
                    "trainer.limit_test_batches=2", "module.log_images=0", "callbacks.checkpoint.save_top_k=2"], out)
    return report, out


def test_rgb_model_trains_on_the_first_three_channels(rgb_uneven):
    report, out = rgb_uneven
    assert report["model"]["in_channels"] == 3 and report["global_step"] == 3
    assert math.isfinite(report["train_loss_first"]) and math.isfinite(report["train_loss_last"])
    net, meta = load_segmenter(out / "checkpoints" / "last.ckpt")
    assert meta["in_channels"] == 3 and net.backbone.features[0][0].in_channels == 3


def test_training_step_drops_the_depth_channel_for_an_rgb_model():
    from semmap.lit.segmentation import SegmentationModule

    torch.manual_seed(0)
    module = SegmentationModule(mobilenet_rgbd(width_mult=0.25, in_channels=3), torch.optim.Adam,
                                class_weighting=False).eval()  # eval: batch norm of running statistics
    g = torch.Generator().manual_seed(0)
    rgbd, label = torch.rand(2, 4, 32, 32, generator=g), torch.randint(1, NUM_CLASSES, (2, 32, 32), generator=g)
    loss = module.training_step({"rgbd": rgbd, "label": label}, 0)
    other_depth = rgbd.clone()
    other_depth[:, 3] = float("nan")  # the 4th channel must not reach the network
    assert module.training_step({"rgbd": other_depth, "label": label}, 0) == loss
    expected = weighted_cross_entropy(torch.nn.functional.interpolate(
        module.net.forward_train(rgbd[:, :3])["out"], size=(32, 32), mode="bilinear"), label, torch.ones(NUM_CLASSES))
    assert float(loss.detach()) == pytest.approx(float(expected.detach()), rel=1e-6)


def test_the_final_step_is_validated_and_saved_when_max_steps_is_not_a_multiple(rgb_uneven):
    report, out = rgb_uneven
    last = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["global_step"] == 3 and report["last_checkpoint"] == str(out / "checkpoints" / "last.ckpt")
    # validated at steps 2 and 3: with save_top_k=2 both are best-* candidates, the one of step 3 included
    assert sorted(p.name for p in (out / "checkpoints").glob("best-*.ckpt")) == ["best-step2.ckpt", "best-step3.ckpt"]
    assert torch.load(out / "checkpoints" / "best-step3.ckpt", weights_only=True)["global_step"] == 3
    # the report says which weights each block is of
    assert report["val_weights"] == "last" and report["val_step"] == 3
    assert report["test_weights"] == "best" and report["test_checkpoint"] == report["best_checkpoint"]
    assert Path(report["best_checkpoint"]).name in {"best-step2.ckpt", "best-step3.ckpt"}
    saved = json.loads((out / "report.json").read_text())
    assert saved["val_weights"] == "last" and saved["test_weights"] == "best" and "val" in saved and "test" in saved


def test_poly_scheduler_without_max_steps_is_a_config_error():
    import functools

    from semmap.lit.segmentation import SegmentationModule

    net = mobilenet_rgbd(width_mult=0.25)
    for total_iters in (-1, 0):  # trainer.max_steps=-1 when training by epochs
        poly = functools.partial(torch.optim.lr_scheduler.PolynomialLR, total_iters=total_iters, power=0.9)
        module = SegmentationModule(net, functools.partial(torch.optim.SGD, lr=0.1), poly)
        with pytest.raises(ConfigError, match=f"total_iters={total_iters} steps: it needs trainer.max_steps > 0"):
            module.configure_optimizers()
    poly = functools.partial(torch.optim.lr_scheduler.PolynomialLR, total_iters=10, power=1.0)
    config = SegmentationModule(net, functools.partial(torch.optim.SGD, lr=0.1), poly).configure_optimizers()
    config["optimizer"].step()
    config["lr_scheduler"]["scheduler"].step()
    assert config["optimizer"].param_groups[0]["lr"] == pytest.approx(0.09)


@pytest.mark.parametrize("override, message", [
    ("model.in_channels=5", "model.in_channels=5: must be one of 3, 4 (RGB or RGB-D)"),
    ("model.width_mult=-1", "model.width_mult=-1: must be a number > 0"),
    ("num_classes=1", "num_classes=1: must be an integer >= 2 (class ids of the class set, unlabelled (0) included)")])
def test_bad_model_settings_are_one_line_errors(tmp_path, override, message, synthetic):
    result = run_main("train.py", [*SMALL, override, f"output_dir={tmp_path / 'o'}"])
    assert result.code == 2, result.stderr[-2000:]
    assert result.stderr.strip().splitlines() == [f"error: {message}"]
    assert "Traceback" not in result.stderr + result.stdout


# --- the template's conventions: debug configs, loggers, the printed config ------------------------------------
DEBUG = [SYNTHETIC_OVERRIDE, "data.every_n=6", "data.image_size=[60,80]", "datamodule.crop_size=[48,48]",
         "datamodule.num_workers=0", "model.width_mult=0.25", "module.log_images=1", "task.test=false"]


@pytest.mark.slow
def test_debug_configs_and_several_loggers(tmp_path, synthetic):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from helpers import run_main

    fdr = run_main("train.py", [*DEBUG, "debug=fdr", "task.test=true", "extras.print_config=true",
                                f"output_dir={tmp_path / 'fdr'}"])
    assert fdr.code == 0, fdr.stderr[-2000:]
    lines = fdr.stdout.splitlines()
    assert lines[0] == "config" and "├── trainer" in lines and "│   fast_dev_run: true" in lines
    report = json.loads((tmp_path / "fdr" / "report.json").read_text())
    assert report["global_step"] == 1 and "test" in report  # one batch of each stage
    assert not list((tmp_path / "fdr").rglob("*.ckpt"))  # fast_dev_run writes no checkpoint

    overfit = train([*DEBUG, "debug=overfit", "trainer.max_steps=30"], tmp_path / "overfit")
    assert overfit["train_loss_last"] < 0.7 * overfit["train_loss_first"], overfit  # two batches, memorised

    out = tmp_path / "profiled"
    train([*DEBUG, "debug=profiler", "logger=many", "trainer.max_steps=6", "trainer.val_check_interval=3",
           "trainer.log_every_n_steps=1"], out)
    assert "run_training_batch" in (out / "fit-profile.txt").read_text()
    header, *rows = (out / "csv" / "metrics.csv").read_text().splitlines()
    assert "train/loss" in header.split(",") and "val/mean_class_acc" in header.split(",") and len(rows) >= 6
    events = EventAccumulator(str(out / "tensorboard")).Reload()
    assert "train/loss" in events.Tags()["scalars"] and events.Tags()["images"]  # images to TensorBoard
