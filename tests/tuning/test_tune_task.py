"""evaluate.py task=tune end to end on the synthetic scenes with MobileNets trained here for a few steps: its outputs,
validation against its own predictions, the tuned map config, shards merged, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from conftest import SYNTHETIC_OVERRIDE, TEST_SCENES
from helpers import assert_user_error, compose_cfg, run_cli, run_main

SIZE = "data.image_size=[120,160]"
SCENE = "scene0003_00"  # the checkpoints' val split: the tuning scene


def quick_mobilenet(width: float, frames, path: Path, splits: dict, steps: int = 60) -> Path:
    """A MobileNet of this width trained for a few Adam steps on the frames (enough to label rooms unevenly)."""
    from semmap.data.transforms import normalize_rgbd
    from semmap.models.builders import mobilenet_rgbd
    from semmap.models.checkpoint import save_segmenter

    torch.manual_seed(0)
    net = mobilenet_rgbd(width_mult=width)
    x = torch.stack([normalize_rgbd(f.rgb, f.depth, 10.0) for f in frames])
    y = torch.stack([f.label for f in frames])
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    net.train()
    for _ in range(steps):
        batch = torch.randint(len(frames), (6,), generator=gen)
        # inputs rescaled over the tuner's range of r * c, as the paper trained for its rescale and crop
        scale = float(torch.empty(1).uniform_(0.469, 1.0, generator=gen))
        size = [max(8, round(v * scale)) for v in y.shape[-2:]]
        inputs = F.interpolate(x[batch], size=size, mode="bilinear", align_corners=False)
        target = F.interpolate(y[batch][:, None].float(), size=size, mode="nearest")[:, 0].long()
        logits = F.interpolate(net(inputs), size=size, mode="bilinear", align_corners=False)
        loss = F.cross_entropy(logits, target, ignore_index=0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return save_segmenter(net.eval(), path, max_depth=10.0, splits=splits)


@pytest.fixture(scope="module")
def mobilenets(tmp_path_factory):
    from semmap.data.synthetic import SyntheticScenes

    data = SyntheticScenes(num_scenes=TEST_SCENES, image_size=(120, 160), progress=False)
    scenes = data.scenes
    train = data.select_scenes(scenes[:3])
    frames = [train[i] for i in range(0, len(train), 2)]
    splits = {"train": scenes[:3], "val": scenes[3:4], "test": scenes[4:]}
    folder = tmp_path_factory.mktemp("mobilenets")
    torch.set_num_threads(1)
    return {w: quick_mobilenet(w, frames, folder / f"w{w:g}.ckpt", splits) for w in (0.5, 1.0)}


def tune_args(mobilenets, out: Path, *extra: str) -> list[str]:
    return ["task=tune", f"tune.ckpt_w05={mobilenets[0.5]}", f"tune.ckpt_w1={mobilenets[1.0]}", SYNTHETIC_OVERRIDE,
            SIZE, "task.threads=1", "task.progress=false", f"output_dir={out}", *extra]


SMALL = ["tune.accuracy_samples=12", "tune.frames_per_sample=2", "tune.timing_samples=13", "tune.timing_frames=1",
         "tune.density_samples=2", "tune.candidates=60", "tune.validate=1", "task.figures=false"]


def brute_front(acc, dens, ok):
    return [ok[i] and not any(ok[j] and acc[j] >= acc[i] and dens[j] >= dens[i] and (acc[j] > acc[i] or dens[j] > dens[i])
                              for j in range(len(acc))) for i in range(len(acc))]


TUNED = ["tune.accuracy_samples=96", "tune.frames_per_sample=4", "tune.timing_samples=40", "tune.candidates=400",
         "tune.validate=3"]


@pytest.fixture(scope="module")
def tuned(mobilenets, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    conf = tmp_path_factory.mktemp("conf")
    # a fresh process, as a user runs it: the timings inside a long test process drift (they read 10-20% slower,
    # and a run of frames at one setting faster than the timing samples predict), which is not the machine's speed
    result = run_cli("evaluate.py", tune_args(mobilenets, out, *TUNED, f"tune.write_config={conf / 'map' / 'tuned.yaml'}"))
    assert result.returncode == 0, result.stderr[-3000:]
    return out, conf, result


@pytest.mark.slow
def test_a_small_tune_writes_its_front_and_report(tuned):
    out, _, result = tuned
    for name in ("pareto.json", "report.json", "report.md", "report.html", "samples.json", "figures/accuracy.png",
                 "figures/pareto_front.png", "figures/timing_fit.png"):
        assert (out / name).stat().st_size > 0, name
    rows = json.loads((out / "pareto.json").read_text())
    report = json.loads((out / "report.json").read_text())
    assert len(rows) == 400
    keys = {"w", "r", "c", "s", "I", "pred_overall_acc", "pred_class_acc", "density", "pred_ms", "feasible", "on_front"}
    assert keys <= set(rows[0])
    for r in rows:
        assert r["w"] in (0.5, 1.0) and 0.469 <= r["r"] * r["c"] and 1 <= r["s"] <= 5 and 0 <= r["I"] <= 5
        assert r["density"] == pytest.approx(r["r"] ** 2 * r["c"] ** 2 / r["s"])
        assert r["feasible"] == (r["pred_ms"] / r["s"] <= report["keyframe_ms"])
    acc = [r["pred_overall_acc"] for r in rows]
    assert [r["on_front"] for r in rows] == brute_front(acc, [r["density"] for r in rows],
                                                        [r["feasible"] for r in rows])
    for key in ("timing_fit", "keyframe_ms", "samples", "mutual_information", "validation"):
        assert key in report, key
    assert report["keyframe_ms"] == 1040.0
    for name in ("net", "crf"):
        fit = report["timing_fit"][name]
        assert fit["range_ms"][0] < fit["range_ms"][1] and fit["rmse_ms"] > 0 and len(fit["coef"]) in (6, 9)
    assert report["samples"]["accuracy"] == 96 and report["samples"]["timing"] == 40
    model = {(m["w"], m["I"]): m for m in report["accuracy_model"]}
    assert len(model) == 12 and all(m["n"] == 8 for m in model.values())
    # the trained networks label the rooms, unevenly: accuracy well above chance and not the same everywhere
    assert 0.2 < model[(1.0, 0)]["overall"] < 1.0
    assert np.std([m["overall"] for m in model.values()]) > 0.005
    mi = report["mutual_information"]
    assert mi["cells"] == 12 and mi["samples"] == 96
    for target in ("overall", "per_class"):
        assert all(mi[target][k] >= 0 for k in ("r", "c", "rc", "I_given_w"))
    # the density model against the single-view map of the whole scene: within a few percent
    assert report["density_fit"]["max_rel_error"] < 0.05
    assert "chosen:" in result.stdout and "Table 2" in (out / "report.md").read_text()


def timing_misses(report: dict) -> list[dict]:
    """The validation runs whose measured time is outside twice the fitted RMSE of its prediction."""
    return [v for v in report["validation"]
            if not abs(v["measured"]["ms"] - v["predicted"]["ms_now"]) <= 2 * v["predicted"]["rmse_ms_now"]]


@pytest.mark.slow
def test_validation_runs_land_within_the_bands_of_their_predictions(tuned, mobilenets, tmp_path):
    out, _, _ = tuned
    report = json.loads((out / "report.json").read_text())
    validation = report["validation"]
    assert len(validation) == min(3, report["on_front"]) >= 1
    for v in validation:
        p, m = v["predicted"], v["measured"]
        assert m["inference_frames"] >= 1 and m["points"] > 0
        # within the band of the prediction's held-out error (the accuracy model's leave-one-out RMSE) and the
        # measurement's standard error over its views, combined
        fit = report["accuracy_fit"]
        assert p["overall_rmse"] == fit["loo_rmse"][fit["kind"]]["overall"] > 0
        assert p["class_rmse"] == fit["loo_rmse"][fit["kind"]]["per_class"] > 0
        assert report["validation_bands"] == {"accuracy_rmse": 2.0, "time_rmse": 2.0}
        assert abs(m["overall_acc"] - p["overall_acc"]) <= 2 * math.hypot(p["overall_rmse"], m["overall_se"]), v
        assert abs(m["class_acc"] - p["class_acc"]) <= 2 * math.hypot(p["class_rmse"], m["class_se"]), v
        # the density model counts K / s inference frames where a scene of K keyframes has ceil(K / s)
        frames = m["keyframes"] / v["s"]
        assert v["density_rel_error"] == pytest.approx(frames / math.ceil(frames) - 1, abs=0.03)
        assert v["within"]["overall_acc"] and v["within"]["class_acc"]
        # time: the prediction at the machine's speed now (timing samples measured again just before these runs)
        drift = report["machine_drift"]
        assert len(drift["samples"]) == 6 and 0.6 < drift["factor"] < 1.6
        assert drift["factor"] == pytest.approx(float(np.median(drift["ratios"])))
        assert p["ms_now"] == pytest.approx(p["ms"] * drift["factor"])
        assert p["rmse_ms_now"] == pytest.approx(p["rmse_ms"] * drift["factor"])
        assert v["within"]["ms"] == (abs(m["ms"] - p["ms_now"]) <= 2 * p["rmse_ms_now"])
        fits = report["timing_fit"]  # the RMSE of what is predicted: the network alone, or network + CRF as one
        assert p["rmse_ms"] == (fits["total"]["rmse_ms"] if v["I"] > 0 else fits["net"]["rmse_ms"])
    # Times: each run within twice the held-out RMSE of its prediction at the machine's speed now. A correct model
    # still misses a 2-sigma band now and then (about 1 run in 20 with Gaussian errors), so a setting that misses
    # is measured again, afresh (a new tune: new timing samples, the same front), up to twice before it counts.
    setting = lambda v: (v["w"], v["r"], v["c"], v["s"], v["I"])  # noqa: E731
    missed = {setting(v): v for v in timing_misses(report)}
    for attempt in range(2):
        if not missed:
            break
        again = tmp_path / f"again{attempt}"
        result = run_cli("evaluate.py", tune_args(mobilenets, again, *TUNED, "task.figures=false"))
        assert result.returncode == 0, result.stderr[-3000:]
        second = json.loads((again / "report.json").read_text())
        assert {setting(v) for v in second["validation"]} >= set(missed)  # the same settings, measured anew
        still = {setting(v) for v in timing_misses(second)}
        missed = {k: v for k, v in missed.items() if k in still}
    assert not missed, list(missed.values())


@pytest.mark.slow
def test_the_tuned_config_loads_as_a_map_config_and_maps(tuned, mobilenets, tmp_path):
    out, conf, _ = tuned
    chosen = json.loads((out / "report.json").read_text())["chosen"]
    cfg = compose_cfg("evaluate", ["task=maps", "map=tuned", f"hydra.searchpath=[file://{conf}]", SYNTHETIC_OVERRIDE],
                      tmp_path)
    assert cfg.map.rescale == pytest.approx(chosen["r"], abs=1e-4) and cfg.map.skip == chosen["s"]
    assert cfg.map.crop == pytest.approx(chosen["c"], abs=1e-4) and cfg.crf.iterations == chosen["I"]
    assert cfg.labels.name == "segmenter"
    assert Path(cfg.labels.ckpt_path) == Path(mobilenets[chosen["w"]]).resolve()
    result = run_main("evaluate.py", ["task=maps", "map=tuned", f"hydra.searchpath=[file://{conf}]", SYNTHETIC_OVERRIDE,
                                      SIZE, f"task.scenes=[{SCENE}]", "map.methods=[single_view]", "task.export=false",
                                      "task.figures=false", "task.progress=false", f"output_dir={tmp_path / 'maps'}"])
    assert result.code == 0, result.stderr[-2000:]
    report = json.loads((tmp_path / "maps" / "report.json").read_text())
    assert report["parameters"] == {"w": chosen["w"], "r": pytest.approx(chosen["r"], abs=1e-4),
                                    "c": pytest.approx(chosen["c"], abs=1e-4), "s": chosen["s"], "I": chosen["I"]}


@pytest.mark.slow
def test_shards_run_in_parallel_and_merge_into_the_same_samples(tuned, mobilenets, tmp_path):
    out, _, _ = tuned
    shards = tmp_path / "shards"
    args = tune_args(mobilenets, shards, "tune.accuracy_samples=12", "tune.frames_per_sample=4")
    result = run_cli("evaluate.py", ["-m", *args, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                                     "tune.shard=0/2,1/2"])
    assert result.returncode == 0, result.stderr[-3000:]
    dirs = sorted(p for p in shards.iterdir() if (p / "samples.json").exists())
    assert len(dirs) == 2
    merged_out = tmp_path / "merged"
    result = run_main("evaluate.py", tune_args(mobilenets, merged_out, *SMALL, "tune.frames_per_sample=4",
                                               f"tune.merge=[{dirs[0]},{dirs[1]}]"))
    assert result.code == 0, result.stderr[-3000:]
    merged = json.loads((merged_out / "samples.json").read_text())["accuracy"]
    whole = json.loads((out / "samples.json").read_text())["accuracy"][:12]  # sample k is the same in any run
    assert [m["index"] for m in merged] == list(range(12))
    for a, b in zip(merged, whole):
        assert a["frames"] == b["frames"] and (a["w"], a["I"], a["r"], a["c"]) == (b["w"], b["I"], b["r"], b["c"])
        assert a["overall_acc"] == pytest.approx(b["overall_acc"], abs=1e-9)
    assert json.loads((merged_out / "report.json").read_text())["samples"]["merged"]["missing"] == 0
    # a run of other settings does not merge; shards that overlap do not either
    bad = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "bad", *SMALL, f"tune.merge=[{dirs[0]}]"))
    assert_user_error(bad, str(dirs[0] / "samples.json"), "frames_per_sample")
    bad = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "bad2", *SMALL, "tune.frames_per_sample=4",
                                            f"tune.merge=[{dirs[0]},{dirs[0]}]"))
    assert_user_error(bad, "overlap")


@pytest.mark.slow
def test_no_real_time_setting_says_so_and_names_the_fastest(mobilenets, tmp_path):
    result = run_main("evaluate.py", tune_args(mobilenets, tmp_path, *SMALL, "tune.keyframe_ms=0.01"))
    line = assert_user_error(result, "no setting meets the real-time deadline", "the fastest of 60 candidates is w=")
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["feasible"] == 0 and report["message"] in line and report["validation"] == []
    assert not any(r["feasible"] or r["on_front"] for r in json.loads((tmp_path / "pareto.json").read_text()))


@pytest.mark.slow
def test_bad_input_is_refused_before_any_work(mobilenets, tmp_path):
    from semmap.models.builders import pspnet_mobilenet_v2
    from semmap.models.checkpoint import save_segmenter

    wrong = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "a", f"tune.ckpt_w1={mobilenets[0.5]}"))
    assert_user_error(wrong, str(mobilenets[0.5]), "width 0.5, not 1", "tune.ckpt_w1")
    psp = save_segmenter(pspnet_mobilenet_v2(), tmp_path / "psp.ckpt", max_depth=10.0)
    wrong = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "b", f"tune.ckpt_w05={psp}"))
    assert_user_error(wrong, str(psp), "not a MobileNet")
    none = run_main("evaluate.py", ["task=tune", SYNTHETIC_OVERRIDE, f"output_dir={tmp_path / 'c'}"])
    assert_user_error(none, "tune.ckpt_w05=CKPT")
    few = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "d", "tune.timing_samples=8"))
    assert_user_error(few, "tune.timing_samples=8", "at least 13")
    both = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "e", "tune.shard=0/2", f"tune.merge=[{tmp_path}]"))
    assert_user_error(both, "tune.shard", "tune.merge")
    shard = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "f", "tune.shard=3/2"))
    assert_user_error(shard, "tune.shard=3/2")
    auto = run_main("evaluate.py", tune_args(mobilenets, tmp_path / "g", *SMALL, "tune.keyframe_ms=auto"))
    assert_user_error(auto, "tune.keyframe_ms=auto", "poses=orb")
    for name in "abcdef":
        assert not (tmp_path / name / "report.json").exists()


@pytest.mark.slow
def test_keyframe_interval_auto_is_the_orb_front_ends_keyframe_rate(mobilenets, tmp_path):
    from hydra.utils import instantiate

    from semmap.tasks.tune import keyframe_interval

    cfg = compose_cfg("evaluate", tune_args(mobilenets, tmp_path, "tune.keyframe_ms=auto", "poses=orb"), tmp_path)
    dataset = instantiate(cfg.data.dataset)
    ms, info = keyframe_interval(cfg, dataset, [SCENE], progress=False)
    frames = dataset.select_scenes([SCENE])
    span = len(frames) / 30.0  # ScanNet's 30 frames per second
    assert info["keyframes"] >= 2 and ms == pytest.approx(1000 * span / info["keyframes"], rel=1e-6)
    assert math.isfinite(ms)
