"""The frame loop of task=segmentation (with its refine seam), model comparison, and the search summary."""

import json
import math

import pytest
import torch
from omegaconf import OmegaConf

from semmap.errors import ConfigError, DataError
from semmap.models import mobilenet_rgbd, pspnet_mobilenet_v2, save_segmenter
from semmap.tasks.search import loguniform, summarize
from semmap.tasks.segmentation import evaluate_frames, select_split

from conftest import SYNTHETIC_OVERRIDE
from helpers import Frames, compose_cfg, run_main


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return mobilenet_rgbd(width_mult=0.25).eval()


def test_refine_seam_scores_network_and_refined_labels(net, synthetic):
    frames = Frames(synthetic, [0, 90, 170])
    seen = []

    def oracle(probs, rgb):  # a refiner that knows the truth: refined accuracy must be 100%
        seen.append((tuple(probs.shape), rgb.dtype, rgb.shape))
        assert torch.allclose(probs.sum(0), torch.ones(()), atol=1e-5) and probs[0].max() == 0
        label = synthetic[frames.indices[len(seen) - 1]].label
        return torch.nn.functional.one_hot(label, 21).permute(2, 0, 1).float()

    result = evaluate_frames(net, frames, max_depth=10.0, refine=oracle, examples=2, progress=False)
    assert seen == [((21, 480, 640), "uint8", (480, 640, 3))] * 3
    labelled = sum(int((synthetic[i].label > 0).sum()) for i in frames.indices)
    assert int(result.confusion.sum()) == int(result.refined.sum()) == labelled
    assert int(result.refined.diagonal().sum()) == labelled  # every labelled pixel right after refinement
    assert result.confusion.diagonal().sum() < labelled and result.confusion[:, 0].sum() == 0
    assert result.frames == 3 and len(result.examples) == 2 and set(result.examples[0]["preds"]) == {"network", "refined"}
    assert len(result.ms_net) == 3 and result.ms_per_frame > 0 and result.refine_ms_per_frame >= 0
    plain = evaluate_frames(net, frames, max_depth=10.0, progress=False)
    assert torch.equal(plain.confusion, result.confusion) and plain.refined is None


def test_non_finite_depth_and_unlabelled_frames_are_clear_errors(net, synthetic, seven_scenes):
    with pytest.raises(DataError, match=r"scene0000_00.*depth.*non-finite"):
        evaluate_frames(net, Frames(synthetic, [0, 1], corrupt=1, pixel=(10, 10)), max_depth=10.0, progress=False)
    with pytest.raises(DataError, match="has no labels"):
        evaluate_frames(net, Frames(seven_scenes, [0]), max_depth=10.0, progress=False)


def test_non_finite_network_output_is_blamed_on_the_network(synthetic):
    from semmap.refine import FastDenseCRF

    nan_net = torch.nn.Conv2d(4, 21, 1)  # a network whose output is NaN everywhere, on finite input
    torch.nn.init.constant_(nan_net.weight, float("nan"))
    frames = Frames(synthetic, [0, 1])
    with pytest.raises(DataError, match=r"^the segmenter: the network gives NaN/inf logits on frame "
                                        r"scene0000_00/0 \(whose input is finite\)"):
        evaluate_frames(nan_net, frames, max_depth=10.0, refine=FastDenseCRF(iterations=1), progress=False)


def test_split_selection(synthetic):
    meta = {"splits": {"train": ["scene0000_00"], "val": ["scene0003_00"], "test": ["scene0004_00"]}}
    frames, scenes = select_split(synthetic, meta, "test", "m.ckpt")
    assert scenes == ["scene0004_00"] and len(frames) == 36
    assert select_split(synthetic, meta, None, "m.ckpt")[0] is synthetic
    with pytest.raises(DataError, match="m.ckpt: records no val split"):
        select_split(synthetic, {"splits": {}}, "val", "m.ckpt")
    with pytest.raises(ConfigError, match="not in this dataset"):
        select_split(synthetic, {"splits": {"test": ["elsewhere"]}}, "test", "m.ckpt")


def test_split_scenes_is_one_choice_for_every_task(synthetic):
    from semmap.tasks.splits import split_dataset, split_scenes

    meta = {"splits": {"train": ["scene0000_00"], "val": [], "test": ["scene0004_00", "scene0002_00"]}}
    assert split_scenes("test", meta, synthetic, checkpoint="m.ckpt") == ["scene0004_00", "scene0002_00"]
    assert split_scenes(None, meta, synthetic) == synthetic.scenes and split_scenes(None, None, synthetic) == synthetic.scenes
    view, scenes = split_dataset("test", meta, synthetic, checkpoint="m.ckpt")
    assert [r.scene for r in view.records[::60]] == scenes == ["scene0004_00", "scene0002_00"]
    assert split_dataset(None, meta, synthetic)[0] is synthetic
    with pytest.raises(ConfigError, match="task.split must be train, val, test or null, got 'dev'"):
        split_scenes("dev", meta, synthetic, checkpoint="m.ckpt")
    for empty in ({}, {"splits": {}}, meta):  # not recorded, or recorded empty: the checkpoint is named
        with pytest.raises(DataError) as error:
            split_scenes("val", empty, synthetic, checkpoint="m.ckpt")
        assert str(error.value) == "m.ckpt: records no val split; use task.split=null to use every frame"
    with pytest.raises(ConfigError, match="needs labels=segmenter with a checkpoint that records its splits"):
        split_scenes("val", None, synthetic)  # no checkpoint at all (labels=gt)
    with pytest.raises(ConfigError) as error:
        split_scenes("test", {"splits": {"test": ["elsewhere"]}}, synthetic, checkpoint="m.ckpt",
                     null_hint="evaluate every frame")
    assert str(error.value) == (f"the checkpoint's test scenes ['elsewhere'] are not in this dataset (scenes: "
                                f"{synthetic.scenes}); use task.split=null to evaluate every frame")


def test_compare_models_writes_the_papers_table(tmp_path, synthetic):
    from semmap.tasks import compare_models

    torch.manual_seed(0)
    splits = {"train": ["scene0000_00"], "val": ["scene0003_00"], "test": ["scene0004_00"]}
    a = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "a.ckpt", max_depth=10.0, splits=splits)
    b = save_segmenter(pspnet_mobilenet_v2(), tmp_path / "b.ckpt", max_depth=10.0, splits=splits)
    out = tmp_path / "cmp"
    out.mkdir()
    cfg = compose_cfg("evaluate", ["task=compare_models", f"ckpt_paths=[{a},{b}]", SYNTHETIC_OVERRIDE, "data.every_n=20",
                                   "data.image_size=[120,160]"], out)
    compare_models.run(cfg, out)
    report = json.loads((out / "report.json").read_text())
    assert [m["arch"] for m in report["models"]] == ["mobilenet_rgbd", "pspnet_mobilenet_v2"]
    assert report["scenes"] == ["scene0004_00"] and report["frames"] == 2
    for row in report["models"]:
        assert 0 <= row["pixel_acc"] <= 1 and 0 <= row["miou"] <= 1 and row["ms_per_image"] > 0
    assert report["models"][1]["size_mb"] == pytest.approx(
        sum(t.numel() * 4 for t in list(pspnet_mobilenet_v2().parameters()) + list(pspnet_mobilenet_v2().buffers())
            if t.dtype == torch.float32) / 2 ** 20, rel=0.01)
    md = (out / "report.md").read_text()
    assert "| Model name | Pixel Acc.(%) | Mean IoU(%) |" in md and "mobilenet_rgbd w=0.25 RGB-D" in md
    assert (out / "comparison.png").stat().st_size > 5000 and "<table>" in (out / "report.html").read_text()


def test_loguniform_is_reproducible_and_in_range():
    values = [loguniform([1e-4, 1e-2], 0, t, "lr") for t in range(10)]
    assert all(1e-4 <= v <= 1e-2 for v in values) and len(set(values)) == 10
    assert values == [loguniform([1e-4, 1e-2], 0, t, "lr") for t in range(10)]
    assert loguniform([1e-4, 1e-2], 0, 0, "lr") != loguniform([1e-4, 1e-2], 0, 0, "weight_decay")
    logs = [math.log10(v) for v in values]
    assert max(logs) - min(logs) > 0.8  # spread over the decades, not clustered
    with pytest.raises(ValueError):
        loguniform([0, 1], 0, 0, "lr")


def test_search_summary_table_and_best_setting(tmp_path):
    for job, (lr, wd, score) in enumerate([(1e-3, 1e-5, 0.20), (3e-3, 1e-4, 0.31), (1e-2, 1e-6, None)]):
        folder = tmp_path / str(job)
        folder.mkdir()
        OmegaConf.save(OmegaConf.create({"search": {"trial": job}, "optimizer": {"lr": lr, "weight_decay": wd}}),
                       folder / "config.yaml")
        if score is not None:
            (folder / "report.json").write_text(json.dumps({"best_val_mean_class_acc": score}))
    summary = summarize(tmp_path)
    assert summary["best"]["job"] == 1 and summary["best_overrides"] == "optimizer.lr=0.003 optimizer.weight_decay=0.0001"
    assert summary["trials"][2]["status"].startswith("no report")
    md = (tmp_path / "search_summary.md").read_text()
    assert "| 1 | 1 | 0.003 | 0.0001 | 31.00 | best |" in md and (tmp_path / "search_summary.png").is_file()


@pytest.mark.slow
def test_hparams_search_multirun_writes_the_summary(tmp_path, synthetic):
    out = tmp_path / "search"
    result = run_main("train.py", ["hparams_search=random_lr_wd", "search.trial=range(0,2)", SYNTHETIC_OVERRIDE,
                                   "data.every_n=30",
                                  "data.image_size=[60,80]", "datamodule.crop_size=[48,48]", "datamodule.num_workers=0",
                                  "datamodule.batch_size=4", "trainer.max_steps=2", "trainer.val_check_interval=2",
                                  "trainer.enable_progress_bar=false", "task.test=false", f"output_dir={out}"])
    assert result.code == 0, result.stderr[-3000:]
    summary = json.loads((out / "search_summary.json").read_text())
    assert [t["job"] for t in summary["trials"]] == [0, 1] and summary["best"] is not None
    lrs = [t["lr"] for t in summary["trials"]]
    assert lrs == [loguniform([1e-4, 1e-2], 0, t, "lr") for t in (0, 1)]
    assert (out / "search_summary.md").is_file()


TINY_TRAINING = [SYNTHETIC_OVERRIDE, "data.every_n=30", "data.image_size=[60,80]", "datamodule.crop_size=[48,48]",
                 "datamodule.num_workers=0", "datamodule.batch_size=4", "trainer.max_steps=2",
                 "trainer.val_check_interval=2", "trainer.enable_progress_bar=false", "task.test=false",
                 "model.width_mult=0.25"]


@pytest.mark.slow
def test_a_trial_with_a_user_error_fails_alone_and_the_sweep_goes_on(tmp_path, synthetic):
    out = tmp_path / "search"
    result = run_main("train.py", ["hparams_search=random_lr_wd", "search.trial=0", "datamodule.batch_size=4,0",
                                  *TINY_TRAINING[:5], *TINY_TRAINING[6:], f"output_dir={out}"])
    assert result.code == 0, result.stderr[-3000:]
    assert "datamodule.batch_size=0" in result.stderr and "the sweep goes on" in result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads((out / "search_summary.json").read_text())
    done, failed = summary["trials"]
    assert done["status"] == "done" and summary["best"]["job"] == 0
    assert failed["job"] == 1 and failed["status"].startswith("failed: datamodule.batch_size=0: must be")
    assert (out / "1" / "failed.txt").is_file() and not (out / "1" / "report.json").exists()
    # a sweep whose every job fails exits 2, naming where the reasons are
    none = tmp_path / "none"
    result = run_main("train.py", ["hparams_search=random_lr_wd", "search.trial=0", "datamodule.batch_size=0,-1",
                                  *TINY_TRAINING[:5], *TINY_TRAINING[6:], f"output_dir={none}"])
    assert result.code == 2 and "Traceback" not in result.stderr
    assert f"all 2 jobs of the sweep failed (their reasons: {none}/<job>/failed.txt)" in result.stderr
    assert (none / "0" / "failed.txt").is_file() and (none / "1" / "failed.txt").is_file()


@pytest.mark.slow
def test_optuna_search_returns_the_validation_score_of_each_trial(tmp_path, synthetic):
    import yaml

    out = tmp_path / "optuna"
    result = run_main("train.py", ["hparams_search=optuna", "hydra.sweeper.n_trials=3",
                                  "hydra.sweeper.sampler.n_startup_trials=2", *TINY_TRAINING, f"output_dir={out}"])
    assert result.code == 0, result.stderr[-3000:]
    best = yaml.safe_load((out / "optimization_results.yaml").read_text())
    reports = [json.loads((out / str(k) / "report.json").read_text()) for k in range(3)]
    scores = [r["best_val_mean_class_acc"] for r in reports]
    assert best["name"] == "optuna" and best["best_value"] == pytest.approx(max(scores))
    configs = [OmegaConf.load(out / str(k) / "config.yaml") for k in range(3)]
    lrs = [c.optimizer.lr for c in configs]
    assert len(set(lrs)) == 3 and all(1e-4 <= lr <= 1e-2 for lr in lrs)  # each trial its own proposal
    winner = configs[scores.index(max(scores))]
    assert best["best_params"]["optimizer.lr"] == pytest.approx(winner.optimizer.lr)
    summary = json.loads((out / "search_summary.json").read_text())
    assert [t["status"] for t in summary["trials"]] == ["done"] * 3


def test_the_optimised_metric_is_read_from_the_report():
    from semmap.tasks.runner import metric_value

    report = {"best_val_mean_class_acc": 0.41, "val": {"mean_class_acc": 0.38, "miou": 0.2}, "global_step": 5}
    assert metric_value(report, "val/mean_class_acc") == 0.41  # the best validation, as the checkpoint keeps
    assert metric_value(report, "val/miou") == 0.2 and metric_value(report, "global_step") == 5
    with pytest.raises(ConfigError, match="optimized_metric=val/nothing is not a number in this run's report"):
        metric_value(report, "val/nothing")


def test_compare_models_refuses_checkpoints_of_different_splits(tmp_path):
    from semmap.tasks import compare_models

    splits = {"train": ["scene0000_00"], "val": ["scene0003_00"], "test": ["scene0004_00"]}
    a = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "a.ckpt", max_depth=10.0, splits=splits)
    b = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "b.ckpt", max_depth=10.0,
                       splits={**splits, "test": ["scene0002_00"]})
    c = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "c.ckpt", max_depth=10.0, splits={"val": ["x"]})
    out = tmp_path / "cmp"
    out.mkdir()
    cfg = compose_cfg("evaluate", ["task=compare_models", f"ckpt_paths=[{a},{b}]", SYNTHETIC_OVERRIDE], out)
    message = (f"different test scenes \\({a}: \\['scene0004_00'\\]; {b}: \\['scene0002_00'\\]\\)")
    with pytest.raises(ConfigError, match=message):
        compare_models.run(cfg, out)
    cfg = compose_cfg("evaluate", ["task=compare_models", f"ckpt_paths=[{a},{c}]", SYNTHETIC_OVERRIDE], out)
    with pytest.raises(DataError, match="c.ckpt: records no test split"):
        compare_models.run(cfg, out)
    assert not (out / "report.json").exists()


def test_model_size_leaves_out_the_auxiliary_head():
    from semmap.tasks.segmentation import model_size

    with_aux, without = pspnet_mobilenet_v2(aux=True), pspnet_mobilenet_v2(aux=False)
    assert sum(p.numel() for p in with_aux.parameters()) > sum(p.numel() for p in without.parameters())
    assert model_size(with_aux) == model_size(without)


def test_evaluating_every_frame_warns_about_training_scenes(synthetic, caplog):
    meta = {"splits": {"train": [synthetic.scenes[0]], "test": [synthetic.scenes[-1]]}}
    with caplog.at_level("WARNING"):
        dataset, scenes = select_split(synthetic, meta, None, "model.ckpt")
    assert scenes == synthetic.scenes
    assert f"training scenes ['{synthetic.scenes[0]}'] included" in caplog.text
