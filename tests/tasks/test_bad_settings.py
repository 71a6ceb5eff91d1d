"""Bad settings through the real entry points (train.py, evaluate.py, in this process): exit status 2, one line on
stderr that names the key and the value and says what is allowed, no traceback, and nothing written: the settings
are checked once (semmap.tasks.settings), before Hydra makes the run folder. And the promise behind it: every key
of every shipped config has a rule, and every shipped config passes its rules."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from conftest import SYNTHETIC_OVERRIDE
from helpers import assert_user_error, run_main
from test_configs import PRIMARY, all_options, compose_with, defaults_groups

from semmap.errors import ConfigError
from semmap.tasks.setting_checks import check_settings, leaves
from semmap.tasks.settings import rule_for, rules_of

SMALL = [SYNTHETIC_OVERRIDE, "data.image_size=[60,80]"]
MAPS = ["task=maps", "task.progress=false"]
NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")

# (arguments, needles of the one error line): each a mistake a user makes on the command line
EVALUATE = [
    # non-numeric values
    (["data.every_n=abc"], ["data.every_n=abc: must be an integer >= 1"]),
    ([*MAPS, "labels=gt_noisy", "labels.level=abc"], ["labels.level=abc: must be a number in [0, 1]"]),
    (["seed=abc"], ["seed=abc: must be an integer, or null"]),
    ([*MAPS, "map.max_jump_m=far"], ["map.max_jump_m=far: must be a number > 0"]),
    # a short list
    (["data=frames", "data.root=/data/7scenes", "data.intrinsics=[1,2]"],
     ["data.intrinsics=[1, 2]: must be [fx, fy, cx, cy] (4 numbers)"]),
    # nothing to build, or nothing left once the maps this pose source cannot feed are out
    ([*MAPS, "map.methods=[]"], ["map.methods=[]: there is nothing to build"]),
    ([*MAPS, "map.methods=[multi_view]", "poses=gt"], ["map.methods=[multi_view]", "poses=orb", "poses=gt"]),
    ([*MAPS, "map.methods=[tsdf]"], ["map.methods=[tsdf]: unknown method 'tsdf'"]),
    # negative settings that were silently accepted
    ([*MAPS, "map.max_jump_m=-1"], ["map.max_jump_m=-1: must be a number > 0"]),
    ([*MAPS, "task.inference_eval_frames=-1"], ["task.inference_eval_frames=-1: must be an integer >= 1"]),
    ([*MAPS, "task.inference_eval_frames=0"], ["task.inference_eval_frames=0: must be an integer >= 1"]),
    # ranges, choices and types beyond those
    ([*MAPS, "labels=gt_noisy", "labels.level=1.5"], ["labels.level=1.5: must be a number in [0, 1]"]),
    ([*MAPS, "map.resolutions=[0]"], ["map.resolutions=[0]: must be a list of 1 or more values, each a number > 0"]),
    ([*MAPS, "map.resolutions=[]"], ["map.resolutions=[]: must be a list of 1 or more values"]),
    ([*MAPS, "map.crop=0"], ["map.crop=0: must be a number in (0, 1]"]),
    ([*MAPS, "map.skip=1.5"], ["map.skip=1.5: must be an integer >= 1"]),
    ([*MAPS, "map.occupancy.prob_hit=0.4"], ["map.occupancy.prob_hit=0.4: must be a number in (0.5, 1)"]),
    ([*MAPS, "map.occupancy.clamp_min=0.6"], ["clamp_min=0.6", "clamp_min < occupancy_threshold < clamp_max"]),
    ([*MAPS, "task.figures=maybe"], ["task.figures=maybe: must be true or false"]),
    (["crf.iterations=9"], ["crf.iterations=9: must be an integer in 0..5"]),
    (["crf.backend=nope"], ["crf.backend=nope: must be one of fast, pydensecrf"]),
    (["crf.downsample=8"], ["crf.downsample=8: must be an integer in 1..4"]),
    (["task=segmentation", "ckpt_path=model.ckpt", "task.split=bogus"],
     ["task.split=bogus: must be one of train, val, test, or null"]),
    (["data.image_size=[4,4]"], ["data.image_size=[4, 4]: must be [H, W]", "integer >= 8"]),
    (["data.max_depth=-1"], ["data.max_depth=-1: must be a number > 0"]),  # named, not the keys that copy it
    (["task=track", "align=affine"], ["align=affine: must be one of none, se3, sim3"]),
    (["task=track", "poses=orb", "poses.n_features=10"], ["poses.n_features=10: must be an integer >= 50"]),
    (["task=semslam", "poses.orb.n_features=10"], ["poses.orb.n_features=10: must be an integer >= 50"]),
    (["task=semslam", "poses.orb.source.extractor.min_fast_threshold=30"],
     ["poses.orb.source.extractor.min_fast_threshold=30: must be <= poses.orb.source.extractor.fast_threshold (20)"]),
    (["task=export_onnx", "ckpt_path=model.ckpt", "task.trace_size=[240]"], ["task.trace_size=[240]: must be [H, W]"]),
    (["task=crf_search", "ckpt_path=model.ckpt", "crf.iterations=0"],
     ["crf.iterations=0: must be an integer in 1..5", "leaves the output unchanged"]),
    (["task=crf_search", "ckpt_path=model.ckpt", "crf.search.name=../x"], ["crf.search.name=../x: must be a plain"]),
    (["task=crf_search", "ckpt_path=model.ckpt", "crf.search.ranges.bilateral_srgb=[9,2]"],
     ["crf.search.ranges.bilateral_srgb=[9, 2]: must be [low, high]", "low <= high"]),
    (["task=compare_models"], ["ckpt_paths=[]: must be a list of 1 or more values"]),
    (["task=compare_models", "ckpt_paths=[a.ckpt,b.ckpt]", "task.names=[one]"],
     ["task.names=[one]: must give one name per checkpoint (2 in ckpt_paths)"]),
    (["task=crf_table"], ["reports=[]: must be a list of 1 or more values"]),
    (["task=semslam", "mapper.field.geo_grid=[dense]"],
     ["mapper.field.geo_grid=[dense]: must give one grid kind per geometry scale (2 in"]),
    (["task=semslam", "mapper.field.geo_grid=planes", "mapper.field.geo_resolutions=[0.2,0.1,0.05]"],
     ["mapper.field.geo_resolutions=[0.2, 0.1, 0.05] and mapper.field.app_resolutions=[0.24, 0.03]: must give"]),
    (["task=semslam", "mapper.field.geo_grid=[dense,cubes]"], ["mapper.field.geo_grid=[dense, cubes]: must be one of"]),
    (["task=semslam", "mapper.field.app_resolutions=[0.24]"],
     ["mapper.field.geo_resolutions=[0.12, 0.06] and mapper.field.app_resolutions=[0.24]: must give the same"]),
    (["task=semslam", "mapper.sampling.surface=0"],
     ["mapper.sampling.surface=0 and mapper.sampling.render_stratified=0: a view would be rendered with no samples"]),
    (["task=semslam", "mapper.loss.sem_moves_surface=maybe"],
     ["mapper.loss.sem_moves_surface=maybe: must be true or false"]),
    (["task=semslam", "mapper.loss.sem_trains_shared=sometimes"],
     ["mapper.loss.sem_trains_shared=sometimes: must be true or false"]),
    (["task=semslam", "mapper.tracking.max_loss_growth=1"], ["mapper.tracking.max_loss_growth=1: must be"]),
    (["task=semslam", "mapper.mapping.joint_poses=often"], ["mapper.mapping.joint_poses=often: must be true or false"]),
    (["task=semslam", "mapper.mapping.pose_lr=0"], ["mapper.mapping.pose_lr=0"]),
    (["task=semslam", "mapper.tracking.frame_rgb=-1"], ["mapper.tracking.frame_rgb=-1: must be"]),
    (["task=semslam", "mapper.tracking.frame_rgb=1", "mapper.tracking.optimizer=adam"],
     ["mapper.tracking.frame_rgb=1: the last frame's colour term is part of the Gauss-Newton tracker"]),
    (["task=semslam_ablation", "task.seeds=[0,one]"], ["task.seeds=[0, one]: must be a list", "each an integer"]),
    (["task=semslam_ablation", "task.seeds=[]"], ["task.seeds=[]"]),
    (["map.max_depth=${data.nope}"], ["map.max_depth=${data.nope}: cannot be resolved"]),
    # settings that must be given
    (["task=segmentation"], ["ckpt_path must be set", "task=segmentation"]),
    ([*MAPS, "labels=segmenter"], ["ckpt_path must be set", "labels=segmenter"]),
    ([*MAPS, "labels=files"], ["labels.path must be set", "labels=files"]),
    (["task=track", "poses=file"], ["poses.path must be set", "poses=file"]),
    (["data=scannet"], ["data.root must be set"]),
    (["task=trajectory"], ["est, ref must be set"]),
    # Hydra's own errors: an unknown option, an unknown key, an override that does not parse, an unknown flag
    (["task=nosuch"], ["Could not find 'task/nosuch'", "available: compare_models, crf_compare"]),
    (["no_such_key=1"], ["Could not override 'no_such_key'"]),
    (["data.every_n=[1,"], ["cannot parse the override data.every_n=[1,"]),
    (["--nosuch"], ["unrecognized arguments: --nosuch"]),
]

TRAIN = [
    (["trainer.max_steps=-5"], ["trainer.max_steps=-5: must be an integer >= 1"]),
    (["datamodule.batch_size=0"], ["datamodule.batch_size=0: must be an integer >= 1"]),
    (["optimizer.lr=-1"], ["optimizer.lr=-1: must be a number > 0"]),
    (["trainer.val_check_interval=0"], ["trainer.val_check_interval=0: must be an integer >= 1"]),
    (["datamodule.crop_size=[0,0]"], ["datamodule.crop_size=[0, 0]: must be [H, W]", "integer >= 8"]),
    (["trainer.max_steps=-1"], ["trainer.max_steps=-1", "would never end"]),
    (["optimizer=sgd", "optimizer.momentum=1.5"], ["optimizer.momentum=1.5: must be a number in [0, 1)"]),
    (["datamodule.scale_area=[1.0,0.25]"], ["datamodule.scale_area=[1.0, 0.25]: must be [low, high]"]),
    (["model.width_mult=0"], ["model.width_mult=0: must be a number > 0"]),
    (["data.every_n=abc"], ["data.every_n=abc: must be an integer >= 1"]),
    (["experiment=nosuch"], ["Could not find 'experiment/nosuch'"]),
    # a multirun: the settings the jobs share are checked before the sweep folder is made
    (["hparams_search=random_lr_wd", "search.lr=[1,-1]"], ["search.lr=[1, -1]: must be [low, high]"]),
]


def small(args: list[str]) -> list[str]:
    """The small synthetic data, unless the case names another data= (whose keys are its own)."""
    return SMALL if not any(a.startswith("data=") for a in args) else ["data.image_size=[60,80]"]


def assert_nothing_written(out):
    assert not out.exists() or not any(out.iterdir()), sorted(p.name for p in out.iterdir())


@pytest.mark.parametrize("args, needles", EVALUATE, ids=[" ".join(a) for a, _ in EVALUATE])
def test_bad_evaluate_setting_is_one_line_before_anything_is_written(args, needles, tmp_path):
    out = tmp_path / "out"
    assert_user_error(run_main("evaluate.py", [*small(args), *args, f"output_dir={out}"]), *needles)
    assert_nothing_written(out)


@pytest.mark.parametrize("args, needles", TRAIN, ids=[" ".join(a) for a, _ in TRAIN])
def test_bad_train_setting_is_one_line_before_anything_is_written(args, needles, tmp_path):
    out = tmp_path / "out"
    assert_user_error(run_main("train.py", [*SMALL, *args, f"output_dir={out}"]), *needles)
    assert_nothing_written(out)


@NO_GPU
@pytest.mark.parametrize("script, args, needle", [
    ("evaluate.py", ["device=cuda"], "device=cuda: must be cpu, or cuda[:N] on a machine with a CUDA GPU "
                                     "(this machine has none)"),
    ("evaluate.py", ["crf.device=cuda:1"], "crf.device=cuda:1: must be cpu, auto, or cuda[:N]"),
    ("evaluate.py", [*MAPS, "device=cuda"], "device=cuda: must be cpu"),
    ("train.py", ["trainer=gpu"], "trainer.accelerator=gpu: must be cpu, auto, or gpu or cuda on a machine with a "
                                  "CUDA GPU (this machine has none)")])
def test_a_gpu_on_a_machine_without_one(script, args, needle, tmp_path):
    out = tmp_path / "out"
    assert_user_error(run_main(script, [*SMALL, *args, f"output_dir={out}"]), needle)
    assert_nothing_written(out)


def test_output_dir_that_is_a_file(tmp_path):
    file = tmp_path / "report.json"
    file.write_text("{}\n")
    assert_user_error(run_main("evaluate.py", [*SMALL, f"output_dir={file}"]),
                      f"output_dir={file}: is a file, not a folder")
    assert_user_error(run_main("train.py", [*SMALL, f"output_dir={file / 'run'}"]),
                      f"output_dir={file / 'run'}: {file} is a file")
    assert file.read_text() == "{}\n"


def test_the_check_runs_in_the_task_when_the_callback_is_removed(tmp_path):
    """Without the hydra.callbacks entry, run_task checks the same settings before it writes config.yaml."""
    out = tmp_path / "out"
    result = run_main("evaluate.py", [*SMALL, "~hydra.callbacks.settings", "data.every_n=abc", f"output_dir={out}"])
    assert_user_error(result, "data.every_n=abc: must be an integer >= 1")
    assert not (out / "config.yaml").exists()


# --- the promise: a rule for every key of every shipped config, and the shipped configs pass their rules ------------

def compositions():
    """(primary, overrides) for each primary config alone and with each option of each of its groups."""
    for primary in PRIMARY:
        groups = defaults_groups(primary)
        yield primary, []
        for group, option in all_options():
            if group.split("/")[0] in groups:
                yield primary, [f"{group}={option}"]


COMPOSITIONS = list(compositions())
IDS = [" ".join([p, *o]) for p, o in COMPOSITIONS]


@pytest.mark.parametrize("primary, overrides", COMPOSITIONS, ids=IDS)
def test_every_key_of_every_shipped_config_has_a_rule(primary, overrides):
    cfg = compose_with(primary, overrides)
    rules = rules_of(cfg)
    keys = [leaf.key for leaf in leaves(cfg, rules)]
    assert len(keys) > 20
    assert [k for k in keys if rule_for(k, rules) is None] == []


def test_a_key_without_a_rule_is_found():
    cfg = compose_with("evaluate", ["+data.new_key=1", "+map.new_group.size=2"])
    rules = rules_of(cfg)
    uncovered = [leaf.key for leaf in leaves(cfg, rules) if rule_for(leaf.key, rules) is None]
    assert uncovered == ["data.new_key", "map.new_group.size"]


# values a config leaves to the user (???), or that a task or group option needs
REQUIRED = {"data.root": "/data/set", "est": "est.txt", "ref": "ref.txt", "ckpt_path": "model.ckpt",
            "ckpt_paths": ["a.ckpt"], "reports": ["a/report.json"], "labels.path": "labels", "poses.path": "poses.txt",
            "labels.ckpt_path": "model.ckpt", "task.runs": ["runs/0"], "classes.path": "classes.tsv"}


@pytest.mark.parametrize("primary, overrides", COMPOSITIONS, ids=IDS)
def test_every_shipped_config_passes_its_rules(primary, overrides, tmp_path):
    if "trainer=gpu" in overrides and not torch.cuda.is_available():
        pytest.skip("trainer=gpu needs a GPU")
    cfg = compose_with(primary, [*overrides, f"output_dir={tmp_path}"])
    (tmp_path / "classes.tsv").write_text("1\tshelf\t1\t2\t3\n")  # classes=file counts the classes of its file
    required = {**REQUIRED, "classes.path": str(tmp_path / "classes.tsv")}
    for key, value in required.items():
        parent, _, name = key.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if node is not None and name in node.keys() and (OmegaConf.is_missing(node, name) or node[name] in (None, [])):
            node[name] = value
    check_settings(cfg)


def test_a_rule_says_what_is_allowed():
    from semmap.tasks.setting_rules import choice, integer, list_of, number, pair

    assert integer(1).message("trainer.max_steps", -5) == "trainer.max_steps=-5: must be an integer >= 1"
    assert number(above=0, hi=1).what() == "a number in (0, 1]"
    assert integer(0, 5).what() == "an integer in 0..5"
    assert choice("a", "b", null=True).message("k", "c") == "k=c: must be one of a, b, or null"
    assert list_of(integer(8), length=2, kind="[H, W]").message("k", [0, 0]) == \
        "k=[0, 0]: must be [H, W]: a list of 2 values, each an integer >= 8"
    assert not pair(number(above=0)).allows([2, 1]) and pair(number(above=0)).allows([1, 2])
    assert not integer(1).allows(True) and not integer(1).allows(2.0) and number(0).allows(2)
    assert not number(0).allows(float("nan")) and not number(0).allows(float("inf"))
    assert choice(-1.0).allows(-1) and not choice(21).allows(21.0)
    with pytest.raises(ConfigError, match="trainer.max_steps=0: must be an integer >= 1 or -1"):
        check_settings(compose_with("train", ["trainer.max_steps=0"]))


def test_a_cuda_device_is_allowed_where_the_machine_has_one(monkeypatch):
    from semmap.tasks import setting_rules, settings

    monkeypatch.setattr(setting_rules, "_cuda_count", lambda: 1)
    assert settings.device.allows("cuda") and settings.device.allows("cuda:0") and settings.device.allows("cpu")
    assert not settings.device.allows("cuda:1") and not settings.device.allows("auto")
    assert settings.device.message("device", "cuda:1") == \
        "device=cuda:1: must be cpu, or cuda[:N] on a machine with a CUDA GPU (this machine has 1)"
    monkeypatch.setattr(setting_rules, "_cuda_count", lambda: 0)
    assert not settings.device.allows("cuda") and settings.crf_device.allows("auto")


@pytest.mark.parametrize("task", ["semslam", "semslam_ablation"])
def test_the_online_sem_slam_tasks_refuse_a_cuda_device_on_a_gpu_machine(monkeypatch, task):
    from semmap.tasks import setting_rules

    monkeypatch.setattr(setting_rules, "_cuda_count", lambda: 1)  # the device rule passes, as on a GPU machine
    overrides = [f"task={task}", "poses=semslam", "device=cuda"]
    with pytest.raises(ConfigError, match=f"device=cuda: task={task} runs on the CPU only .* give device=cpu"):
        check_settings(compose_with("evaluate", overrides))
    check_settings(compose_with("evaluate", [f"task={task}", "poses=semslam", "device=cpu"]))


def test_the_sem_slam_map_refuses_to_fit_itself_on_a_cuda_device(monkeypatch, tmp_path):
    from semmap.tasks import setting_rules

    monkeypatch.setattr(setting_rules, "_cuda_count", lambda: 1)
    maps = ["task=maps", "map.methods=[single_view,semslam]"]
    with pytest.raises(ConfigError, match=r"map.builders.semslam.device=cuda: without map.semslam.ckpt_path .* "
                                          r"give map.builders.semslam.device=cpu"):
        check_settings(compose_with("evaluate", [*maps, "device=cuda"]))
    check_settings(compose_with("evaluate", [*maps, "device=cuda", "map.builders.semslam.device=cpu"]))
    ckpt = tmp_path / "field.ckpt"
    ckpt.write_bytes(b"")
    check_settings(compose_with("evaluate", [*maps, "device=cuda", f"map.semslam.ckpt_path={ckpt}"]))
    check_settings(compose_with("evaluate", ["task=maps", "map.methods=[single_view]", "device=cuda"]))
