"""CRF parameter search and backend comparison: the functions on synthetic frames, the tasks end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from conftest import REPO, SYNTHETIC_OVERRIDE, TEST_SCENES
from helpers import EntryResult, run_main
from semmap.errors import ConfigError
from semmap.refine import FastDenseCRF, PyDenseCRF, labels
from semmap.refine.search import PARAMS, candidates, check_ranges
from semmap.refine.synthetic import coarse_probs
from semmap.tasks.crf_compare import compare, compare_iterations
from semmap.tasks.crf_search import (SegmentedFrame, best_trial, params_file_text, random_search, score,
                                     select_frames)

DEFAULTS = {"gaussian_sxy": 3.0, "gaussian_compat": 3.0, "bilateral_sxy": 80.0, "bilateral_srgb": 13.0,
            "bilateral_compat": 10.0}
RANGES = {"gaussian_sxy": [1.0, 8.0], "gaussian_compat": [0.5, 8.0], "bilateral_sxy": [20.0, 160.0],
          "bilateral_srgb": [3.0, 30.0], "bilateral_compat": [1.0, 15.0]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def val_frames():
    """Two frames of each of two synthetic scenes at 240x320, with unaries made from their ground truth."""
    from semmap.data.synthetic import SyntheticScenes

    dataset = SyntheticScenes(num_scenes=TEST_SCENES, progress=False, image_size=(240, 320))
    frames = []
    for i in select_frames(dataset.select_scenes(dataset.scenes[-2:]), per_scene=2):
        frame = dataset.select_scenes(dataset.scenes[-2:])[i]
        rgb = (frame.rgb.permute(1, 2, 0) * 255).round().to(torch.uint8)
        frames.append(SegmentedFrame(f"{frame.scene}/{frame.frame_id}", coarse_probs(frame.label, scale=8, seed=i)
                                     .half(), rgb, frame.label))
    return frames


def make_fast(**params):
    return FastDenseCRF(iterations=5, **params)


def test_select_frames_takes_evenly_spaced_frames_per_scene(synthetic):
    chosen = select_frames(synthetic, per_scene=2)
    scenes = [synthetic.records[i].scene for i in chosen]
    assert scenes == sorted(s for s in synthetic.scenes for _ in range(2))
    assert [synthetic.records[i].frame_id for i in chosen[:2]] == ["9", "27"]  # middles of 36 frames in halves
    assert len(select_frames(synthetic, per_scene=2, total=3)) == 3


def test_candidates_start_with_the_given_parameters_and_stay_in_range():
    ranges = check_ranges(RANGES)
    trials = candidates(DEFAULTS, ranges, samples=40, seed=1)
    assert len(trials) == 41 and trials[0] == DEFAULTS
    for t in trials[1:]:
        for name, (lo, hi) in ranges.items():
            assert lo <= t[name] <= hi
    # log-uniform: about half the draws fall below the geometric middle of each range
    below = sum(t["bilateral_sxy"] < (20 * 160) ** 0.5 for t in trials[1:])
    assert 10 <= below <= 30
    assert candidates(DEFAULTS, ranges, 5, seed=1) == trials[:6]  # the seed fixes the draws
    with pytest.raises(ConfigError, match="not a CRF parameter"):
        check_ranges({"colour": [1, 2]})
    with pytest.raises(ConfigError, match="low <= high"):
        check_ranges({"bilateral_srgb": [5, 1]})
    for bounds in (5, None, [1, 2, 3], "ab", [1, None]):  # not a [low, high] pair of numbers
        with pytest.raises(ConfigError) as error:
            check_ranges({"bilateral_srgb": bounds})
        assert str(error.value) == f"crf.search.ranges.bilateral_srgb must be [low, high] with 0 < low <= high, " \
                                   f"got {bounds!r}"
    with pytest.raises(ConfigError, match="crf.search.ranges must map CRF parameters to \\[low, high\\], got None"):
        check_ranges(None)
    with pytest.raises(ConfigError, match="samples"):
        candidates(DEFAULTS, ranges, 0)
    with pytest.raises(ConfigError, match="crf.search.samples must be a whole number >= 1, got None"):
        candidates(DEFAULTS, ranges, None)


@pytest.mark.slow
def test_search_improves_on_a_poor_start(val_frames):
    poor = {**DEFAULTS, "bilateral_srgb": 120.0, "bilateral_compat": 15.0}  # blind to colour: smears over edges
    trials = random_search(make_fast, val_frames, poor, RANGES, samples=6, seed=0, progress=False)
    best = best_trial(trials)
    assert trials[0]["start"] and trials[0]["params"] == poor
    assert best["mean_class_acc"] == max(t["mean_class_acc"] for t in trials)
    assert best["mean_class_acc"] > trials[0]["mean_class_acc"] + 0.01
    assert len({round(t["mean_class_acc"], 6) for t in trials}) > 3  # the parameters really change the result


@pytest.mark.slow
def test_search_is_at_least_as_good_as_the_defaults_and_its_file_loads(val_frames, tmp_path):
    trials = random_search(make_fast, val_frames, DEFAULTS, RANGES, samples=4, seed=3, progress=False)
    best = best_trial(trials)
    no_crf = score(FastDenseCRF(iterations=0), val_frames)
    defaults = score(make_fast(**DEFAULTS), val_frames)
    assert best["mean_class_acc"] >= defaults["mean_class_acc"] > no_crf["mean_class_acc"]
    assert score(make_fast(**best["params"]), val_frames)["mean_class_acc"] == pytest.approx(best["mean_class_acc"])
    # the winner as a crf config file: crf=<name> from a folder on Hydra's search path
    (tmp_path / "crf").mkdir()
    (tmp_path / "crf" / "found.yaml").write_text(params_file_text(best["params"], 5, "test"))
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[f"hydra.searchpath=[file://{tmp_path}]", "crf=found"])
    for name in PARAMS:
        assert cfg.crf[name] == pytest.approx(best["params"][name], rel=1e-5)
    assert cfg.crf.backend == "fast" and cfg.crf.refiner.bilateral_srgb == cfg.crf.bilateral_srgb


@pytest.mark.slow
def test_compare_reports_agreement_time_and_gain_per_backend(val_frames):
    refiners = {"pydensecrf": {I: PyDenseCRF(iterations=I) for I in (0, 2, 5)},
                "fast": {I: FastDenseCRF(iterations=I) for I in (0, 2, 5)}}
    report = compare(refiners, val_frames[:2], progress=False)
    assert report["iterations"] == [0, 2, 5]
    assert report["agreement"]["0"] == 1.0
    assert min(report["agreement"].values()) >= 0.97
    for backend in refiners:
        assert report["acc_gain"][backend]["0"] == 0.0
        assert report["acc_gain"][backend]["5"] > 0
        assert all(ms > 0 for ms in report["ms"][backend].values())
    assert abs(report["acc_gain"]["fast"]["5"] - report["acc_gain"]["pydensecrf"]["5"]) <= 0.005


def test_compare_always_measures_against_no_crf():
    assert compare_iterations([3, 1]) == [0, 1, 3]
    assert compare_iterations([5, 5.0, 0]) == [0, 5]
    with pytest.raises(ConfigError, match="task.iterations lists no CRF iterations"):
        compare_iterations([])
    with pytest.raises(ConfigError, match="task.iterations must be a list of CRF iterations, e.g. \\[0,1,5\\], got 3"):
        compare_iterations(3)
    with pytest.raises(ValueError, match=r"refiners at I = 0.*got I = \[2\]"):
        compare({"fast": {2: FastDenseCRF(iterations=2)}}, [], progress=False)


# --- the tasks end to end (a small network with random weights: the plumbing, files and errors) -----------

def evaluate(*overrides: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # the machine is shared: no spinning threads
    return subprocess.run([sys.executable, str(REPO / "evaluate.py"), *overrides, SYNTHETIC_OVERRIDE], cwd=REPO,
                          capture_output=True, text=True, timeout=600, env=env)


def evaluate_here(*overrides: str) -> EntryResult:
    """evaluate.py in this process (helpers.run_main; with one_torch_thread, as OMP_NUM_THREADS=1 above)."""
    return run_main("evaluate.py", [*overrides, SYNTHETIC_OVERRIDE])


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from semmap.data.synthetic import SyntheticScenes
    from semmap.models.builders import mobilenet_rgbd
    from semmap.models.checkpoint import save_segmenter

    scenes = SyntheticScenes(num_scenes=TEST_SCENES, progress=False).scenes
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    return save_segmenter(mobilenet_rgbd(width_mult=0.25), path, max_depth=10.0,
                          splits={"train": scenes[:3], "val": scenes[3:4], "test": scenes[4:]})


@pytest.mark.slow
def test_crf_search_task_writes_trials_and_a_loadable_parameter_file(checkpoint, tmp_path, one_torch_thread):
    out = tmp_path / "search"
    run = evaluate_here("task=crf_search", f"ckpt_path={checkpoint}", f"output_dir={out}", "crf.search.samples=2",
                        "data.image_size=[96,128]", "crf.iterations=2", f"crf.search.save_to={tmp_path}/mine.yaml")
    assert run.code == 0, run.stderr
    report = json.loads((out / "report.json").read_text())
    trials = json.loads((out / "trials.json").read_text())
    assert len(trials) == 3 and trials[0]["start"] and report["best"] in trials
    assert len(report["frames"]) == 2 and all(f.startswith("scene0003_00/") for f in report["frames"])
    assert (out / "search.png").stat().st_size > 5000
    assert (tmp_path / "mine.yaml").read_text() == (out / "crf" / "searched.yaml").read_text()
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[f"hydra.searchpath=[file://{out}]", "crf=searched"])
    assert cfg.crf.iterations == 2
    assert cfg.crf.bilateral_srgb == pytest.approx(report["best"]["params"]["bilateral_srgb"], rel=1e-5)


@pytest.mark.slow
def test_crf_compare_task_report(checkpoint, tmp_path, one_torch_thread):
    run = evaluate_here("task=crf_compare", f"ckpt_path={checkpoint}", f"output_dir={tmp_path}", "task.frames=2",
                        "task.iterations=[3,1]", "data.image_size=[96,128]")  # I = 0 is added: the baseline
    assert run.code == 0, run.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["iterations"] == [0, 1, 3] and set(report["agreement"]) == {"0", "1", "3"}
    assert set(report["ms"]) == set(report["acc_gain"]) == {"pydensecrf", "fast"}
    assert set(report["ms"]["fast"]) == {"0", "1", "3"} and report["acc_gain"]["fast"]["0"] == 0.0
    assert min(report["agreement"].values()) >= 0.97
    assert (tmp_path / "compare.png").stat().st_size > 5000


@pytest.mark.parametrize("overrides, message", [
    (["task=crf_compare", "crf.iterations=7"], "crf.iterations=7: must be an integer in 0..5"),
    (["task=crf_compare", "crf.iterations=null"], "crf.iterations=null: must be an integer in 0..5"),
    (["task=crf_search", "crf.backend=nope"], "crf.backend=nope: must be one of fast, pydensecrf"),
])
def test_task_mistakes_are_one_line_errors(overrides, message, checkpoint, tmp_path):
    run = evaluate(*overrides, f"ckpt_path={checkpoint}", f"output_dir={tmp_path}", "data.image_size=[48,64]")
    assert run.returncode == 2, run.stderr
    assert message in run.stderr and "Traceback" not in run.stderr


@pytest.mark.parametrize("task, overrides, message", [
    ("crf_compare", ["ckpt_path=null"], "ckpt_path must be set"),
    ("crf_search", ["ckpt_path=null"], "ckpt_path must be set"),
    ("crf_compare", ["task.iterations=[0,9]"], r"task.iterations=\[0, 9\]: must be .* an integer in 0..5"),
    ("crf_search", ["crf.search.ranges.bilateral_srgb=[9,2]"], r"bilateral_srgb=\[9, 2\]: must be .*low <= high"),
    ("crf_search", ["crf.search.ranges.bilateral_srgb=5"], r"ranges.bilateral_srgb=5: must be \[low, high\]"),
    ("crf_search", ["crf.iterations=abc"], "crf.iterations=abc: must be an integer in 1..5"),
    ("crf_search", ["crf.iterations=0"], "crf.iterations=0: must be an integer in 1..5 .0 leaves the output unchanged"),
    ("crf_search", ["crf.search.samples=0"], "crf.search.samples"),
    ("crf_search", ["crf.search.name=../x"], "plain file name"),
])
def test_task_config_mistakes_are_config_errors(task, overrides, message, checkpoint, tmp_path):
    from omegaconf import OmegaConf

    from semmap.tasks import crf_compare, crf_search
    from semmap.tasks.setting_checks import check_settings

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[f"task={task}", f"ckpt_path={checkpoint}",
                                                         "output_dir=unused", *overrides])
    assert "ckpt_path=null" in overrides or cfg.ckpt_path == str(checkpoint)
    with pytest.raises(ConfigError, match=message):  # the settings are checked first, as the entry point does
        check_settings(cfg)
        OmegaConf.resolve(cfg)
        (crf_search if task == "crf_search" else crf_compare).run(cfg, tmp_path)


# --- task=segmentation with the CRF: pre_crf / post_crf, the Table 1 shape, the Fig. 1 figure -------------

def segmentation_cfg(checkpoint, out, *overrides):
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=["task=segmentation", f"ckpt_path={checkpoint}",
                                                         f"output_dir={out}", "data.image_size=[96,128]",
                                                         "data.every_n=20", "task.split=val", SYNTHETIC_OVERRIDE,
                                                         *overrides])
    OmegaConf.resolve(cfg)
    out.mkdir(parents=True, exist_ok=True)
    return cfg


@pytest.mark.slow
def test_segmentation_task_reports_pre_and_post_crf(checkpoint, tmp_path):
    from semmap.data.synthetic import SyntheticScenes
    from semmap.evaluation.segmentation import confusion_matrix, metrics_from_confusion
    from semmap.models.checkpoint import load_segmenter
    from semmap.tasks import segmentation
    from semmap.tasks.crf_search import segment_frames

    out = tmp_path / "seg"
    report = segmentation.run(segmentation_cfg(checkpoint, out, "crf.iterations=3", "crf.bilateral_srgb=5",
                                               "task.examples=2"), out)
    saved = json.loads((out / "report.json").read_text())
    for block in ("pre_crf", "post_crf"):
        assert {"overall_acc", "mean_class_acc", "miou"} <= set(saved[block])
    assert saved["crf"] == "FastDenseCRF, I=3" and saved["overall_acc"] == saved["pre_crf"]["overall_acc"]
    # the post-CRF block is the metrics of the refined labels of the same frames, recomputed here
    net, meta = load_segmenter(checkpoint)
    dataset = SyntheticScenes(num_scenes=TEST_SCENES, progress=False, image_size=(96, 128), every_n=20).select_scenes(["scene0003_00"])
    frames = segment_frames(net, dataset, list(range(len(dataset))), meta["max_depth"], progress=False)
    crf = FastDenseCRF(iterations=3, bilateral_srgb=5)
    cm = sum(confusion_matrix(labels(crf(f.probs.float() / f.probs.float().sum(0), f.rgb)), f.label) for f in frames)
    assert saved["post_crf"]["overall_acc"] == pytest.approx(metrics_from_confusion(cm)["overall_acc"], abs=2e-3)
    confusion = json.loads((out / "confusion.json").read_text())  # counts before and after the CRF
    for key, block in (("network", "pre_crf"), ("refined", "post_crf")):
        m = metrics_from_confusion(torch.tensor(confusion[key]))
        assert m["overall_acc"] == pytest.approx(saved[block]["overall_acc"]), key
    assert torch.tensor(confusion["refined"]).sum() == torch.tensor(confusion["network"]).sum() == cm.sum()
    md = (out / "report.md").read_text()
    assert "| Pre-CRF |" in md and "| Post-CRF |" in md and "crf_examples.png" in md
    assert (out / "crf_examples.png").stat().st_size > 10_000 and report["crf_examples"] == "crf_examples.png"


@pytest.mark.slow
def test_segmentation_task_crf_options(checkpoint, tmp_path):
    from semmap.tasks import segmentation

    zero = segmentation.run(segmentation_cfg(checkpoint, tmp_path / "a", "crf.iterations=0", "task.examples=0"),
                            tmp_path / "a")
    assert zero["pre_crf"] == zero["post_crf"]
    ref = segmentation.run(segmentation_cfg(checkpoint, tmp_path / "b", "crf.backend=pydensecrf", "crf.iterations=1",
                                            "task.examples=0"), tmp_path / "b")
    assert ref["crf"] == "PyDenseCRF, I=1" and "post_crf" in ref
    none = segmentation.run(segmentation_cfg(checkpoint, tmp_path / "c", "task.refine=null", "task.examples=0"),
                            tmp_path / "c")
    assert "post_crf" not in none and "pre_crf" not in none
    # the Table 1 of several runs (one per model and split)
    from semmap.errors import DataError
    from semmap.tasks import crf_table

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[
            "task=crf_table", f"reports=[{tmp_path / 'a' / 'report.json'},{tmp_path / 'b' / 'report.json'}]"])
    table = crf_table.run(cfg, tmp_path / "t")
    assert [c["crf"] for c in table["columns"]] == ["FastDenseCRF, I=0", "PyDenseCRF, I=1"]
    assert table["columns"][1]["post_crf"]["overall_acc"] == ref["post_crf"]["overall_acc"]
    md = (tmp_path / "t" / "report.md").read_text()
    assert md.count("| Pre-CRF |") == 1 and md.count(" / ") >= 4
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate",
                      overrides=["task=crf_table", f"reports=[{tmp_path / 'c' / 'report.json'}]"])
    with pytest.raises(DataError, match="no pre_crf"):
        crf_table.run(cfg, tmp_path / "t2")


@pytest.mark.parametrize("task", ["crf_search", "crf_compare"])
def test_crf_tasks_take_the_checkpoints_split(task, tmp_path):
    import importlib

    from omegaconf import OmegaConf

    from semmap.errors import DataError
    from semmap.models.builders import mobilenet_rgbd
    from semmap.models.checkpoint import save_segmenter

    ckpt = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "val_only.ckpt", max_depth=10.0,
                          splits={"val": ["scene0003_00"]})
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[f"task={task}", f"ckpt_path={ckpt}", "task.split=test",
                                                         SYNTHETIC_OVERRIDE, f"output_dir={tmp_path}"])
    OmegaConf.resolve(cfg)
    with pytest.raises(DataError) as error:
        importlib.import_module(f"semmap.tasks.{task}").run(cfg, tmp_path)
    assert str(error.value) == f"{ckpt}: records no test split; use task.split=null to use every frame"
