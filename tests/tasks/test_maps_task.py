"""task=maps on a synthetic scene: the issue's accuracy figures, the report contract, bad input, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from conftest import REPO, SYNTHETIC_OVERRIDE, TEST_SCENES
from helpers import run_main

SCENE = "scene0000_00"
SIZE = [240, 320]
METHOD_KEYS = {"overall_acc", "mean_class_acc", "miou", "coverage", "heldout", "acc_3d", "miou_3d", "bytes",
               "ms_per_frame"}
MULTI_VIEW_KEYS = {"per_pixel", "per_feature", "obs_per_point", "agreement_when_wrong", "kl_when_wrong"}


class CachedScene:
    """One scene's frames held in memory, with the dataset interface task=maps uses."""

    def __init__(self, frames):
        self.frames = frames
        self.scenes = [frames[0].scene]
        self.has_labels = True

    def select_scenes(self, scenes):
        assert list(scenes) == self.scenes
        return self

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def __iter__(self):
        return iter(self.frames)


@pytest.fixture(scope="module")
def scene(synthetic):
    from semmap.data.synthetic import SyntheticScenes

    dataset = SyntheticScenes(num_scenes=TEST_SCENES, scenes=[SCENE], image_size=SIZE, progress=False)
    return CachedScene([dataset[i] for i in range(len(dataset))])


def config(*overrides):
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose(config_name="evaluate", overrides=["task=maps", f"task.scenes=[{SCENE}]",
                                                          "task.progress=false", SYNTHETIC_OVERRIDE, *overrides])


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def build(scene, tmp_path, *overrides):
    """task=maps on the cached scene, its settings checked first as the entry point checks them."""
    from semmap.tasks.maps import build_and_evaluate
    from semmap.tasks.setting_checks import check_settings

    cfg = config(*overrides)
    check_settings(cfg)
    return build_and_evaluate(cfg, scene, tmp_path)


@pytest.mark.slow
def test_ground_truth_labels_and_poses(scene, tmp_path):
    """labels=gt poses=gt: single view above 99%, the Bayesian map at 0.02 m above 97% (2D, inference frames)."""
    report = build(scene, tmp_path, "labels=gt", "poses=gt", "map.methods=[single_view,bayes]",
                   "map.resolutions=[0.02]", "map.keyframe_every=5", "task.figures=false", "task.export=false",
                   "task.inference_eval_frames=6", "task.heldout_frames=6", "task.gt_every=4")
    single, bayes = report["methods"]["single_view"], report["methods"]["bayes_0.02"]
    assert single["overall_acc"] > 0.99 and single["heldout"]["overall_acc"] > 0.99
    assert bayes["overall_acc"] > 0.97 and bayes["heldout"]["overall_acc"] > 0.97
    # pixels without depth in a frame are covered only where another of the 8 inference frames saw them
    assert single["coverage"] > 0.97 and bayes["coverage"] > 0.97
    assert bayes["acc_3d"] > 0.97 and bayes["completeness_3d"] > 0.95
    assert single["points"] > 3 * bayes["voxels"]  # the density of the single-view map
    assert 0 < bayes["octree"]["leaves"] < bayes["known_voxels"]  # uniform free space pruned, as OctoMap does


@pytest.mark.slow
def test_compact_label_states_cost_little_accuracy(scene, tmp_path):
    """bayes_f16 (float16 log-probabilities) and bayes_topk (4 classes and a rest mass) beside bayes on the same
    noisy labels: the same voxels, within a point of its accuracy, in fewer bytes (measured here: 0.0-0.1 points
    lower under Gaussian noise; 1.7 under salt-and-pepper at 0.02 m, where one-hot votes tie)."""
    report = build(scene, tmp_path, "labels=gt_noisy", "labels.noise=gaussian", "labels.level=0.3", "poses=gt",
                   "map.methods=[bayes,bayes_f16,bayes_topk]", "map.resolutions=[0.04]", "map.keyframe_every=5",
                   "task.figures=false", "task.export=false", "task.heldout_frames=3", "task.inference_eval_frames=4",
                   "task.gt_every=6")
    full, half, top = (report["methods"][f"{name}_0.04"] for name in ("bayes", "bayes_f16", "bayes_topk"))
    assert full["voxels"] == half["voxels"] == top["voxels"] and full["overall_acc"] > 0.9
    for compact in (half, top):
        assert abs(compact["overall_acc"] - full["overall_acc"]) < 0.01
        assert abs(compact["acc_3d"] - full["acc_3d"]) < 0.01
    assert top["bytes"] < half["bytes"] < full["bytes"]
    labelled = full["voxels"]
    assert full["bytes"] - half["bytes"] >= 42 * labelled  # 21 float16 log-probabilities saved per voxel


@pytest.mark.slow
def test_bayesian_fusion_beats_single_view_under_salt_and_pepper(scene, tmp_path):
    """labels=gt_noisy salt_pepper 0.3: the Bayesian map is at least 8 points (0.02 m) and 15 points (0.04 m)
    more accurate than the single-view map, which keeps the noise."""
    report = build(scene, tmp_path, "labels=gt_noisy", "labels.noise=salt_pepper", "labels.level=0.3",
                   "map.methods=[single_view,bayes,max]", "map.resolutions=[0.02,0.04]", "map.keyframe_every=4",
                   "task.figures=false", "task.export=false", "task.heldout_frames=4", "task.inference_eval_frames=5",
                   "task.gt_every=6")
    m = report["methods"]
    single = m["single_view"]["overall_acc"]
    assert 0.66 < single < 0.76  # 30% of the pixels redrawn, 1 in 20 to the right class
    assert m["bayes_0.02"]["overall_acc"] > single + 0.08
    assert m["bayes_0.04"]["overall_acc"] > single + 0.15
    assert m["bayes_0.04"]["heldout"]["overall_acc"] > m["single_view"]["heldout"]["overall_acc"] + 0.15
    assert m["max_0.04"]["overall_acc"] > single + 0.1


@pytest.mark.slow
def test_cli_report_with_orb_poses_and_multi_view(tmp_path):
    """The command of the issue, end to end, with every method: report.json keys, maps, pages and figures."""
    out = tmp_path / "run"
    cmd = ["task=maps", "data=synthetic", SYNTHETIC_OVERRIDE, f"task.scenes=[{SCENE}]",
           f"data.image_size=[{SIZE[0]},{SIZE[1]}]", "poses=orb", "labels=gt_noisy", "labels.noise=salt_pepper", "labels.level=0.3",
           "map.methods=[single_view,multi_view,bayes,max]", "map.resolutions=[0.04,0.08]", "map.skip=2",
           "task.progress=false", "task.inference_eval_frames=4", "task.heldout_frames=4", "task.threads=1",
           f"output_dir={out}"]
    result = run_main("evaluate.py", cmd)  # as `python evaluate.py ...` runs it, in this process
    assert result.code == 0, result.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert set(report["methods"]) == {"single_view", "multi_view", "bayes_0.04", "bayes_0.08", "max_0.04", "max_0.08"}
    for key, block in report["methods"].items():
        assert METHOD_KEYS <= set(block), key
        assert ("points" in block) != ("voxels" in block), key
        assert set(block["heldout"]) == {"overall_acc", "mean_class_acc", "miou", "coverage"}
    mv = report["methods"]["multi_view"]
    assert MULTI_VIEW_KEYS <= set(mv)
    assert set(mv["per_feature"]) == {"overall_acc", "mean_class_acc"}
    assert mv["obs_per_point"] >= 1.0 and mv["map_points"] > 100
    assert mv["multi_view"]["overall_acc"] > mv["per_feature"]["overall_acc"] + 0.05  # independent noise fuses away
    assert 0 < mv["agreement_when_wrong"] < 1 and mv["kl_when_wrong"] > 0
    assert report["parameters"] == {"w": None, "r": 1.0, "c": 1.0, "s": 2, "I": None}
    names = {p.name for p in (out / "maps").iterdir()}
    assert names == {"single_view.ply", "multi_view.ply", "bayes_0.04.ply", "bayes_0.04.npz", "bayes_0.04.bt",
                     "bayes_0.04.ot", "bayes_0.08.ply", "bayes_0.08.npz", "bayes_0.08.bt", "bayes_0.08.ot", "max_0.04.ply", "max_0.04.npz",
                     "max_0.08.ply", "max_0.08.npz"}  # and no temporary files
    assert report["map_files"] == sorted(f"maps/{name}" for name in names)  # the report says which are the run's
    assert not [p for p in out.iterdir() if p.name.startswith(".maps")]  # no staging folder left
    from semmap.mapping.export import load_npz, octomap_leaves, read_bt, read_ply

    bayes = report["methods"]["bayes_0.04"]
    vm = load_npz(out / "maps" / "bayes_0.04.npz")
    assert int(vm.occupied_mask().sum()) == bayes["voxels"]
    keys, occupied = octomap_leaves(read_bt(out / "maps" / "bayes_0.04.bt"))
    assert int(occupied.sum()) == bayes["voxels"]
    assert len(read_ply(out / "maps" / "single_view.ply")["x"]) == report["methods"]["single_view"]["points"]
    assert bayes["bytes_disk"] == (out / "maps" / "bayes_0.04.npz").stat().st_size
    for name in ("report.md", "report.html", "maps_top.png", "maps_view.png", "accuracy_vs_resolution.png"):
        assert (out / name).stat().st_size > 0, name
    html = (out / "report.html").read_text()
    assert "bayes_0.08" in html and "max_0.04" in html and "multi_view" in html


@pytest.mark.slow
def test_a_users_map_joins_by_config_alone(scene, tmp_path):
    """A map class written in a test (helpers.MajorityMap: no elements, it renders its most frequent
    class everywhere) is built by +map.extra, scored through render, exported, and reported like the others."""
    report = build(scene, tmp_path, "labels=gt", "poses=gt", "map.methods=[single_view]", "map.keyframe_every=10",
                   "+map.extra.mine._target_=helpers.MajorityMap", "task.inference_eval_frames=3",
                   "task.heldout_frames=3", "task.gt_every=8")
    mine, single = report["methods"]["mine"], report["methods"]["single_view"]
    assert set(single) - set(mine) == {"points"}  # every key but the single-view map's own point count
    assert mine["coverage"] == 1.0 and mine["heldout"]["coverage"] == 1.0  # it draws every pixel
    assert 0.05 < mine["overall_acc"] < 0.9 < single["overall_acc"]
    assert mine["elements"] == 0 and mine["completeness_3d"] == 0.0 and mine["bytes"] == 21 * 8
    assert (tmp_path / "maps" / "mine.txt").read_text().split()[0] == "0"
    assert report["per_scene"][SCENE]["methods"]["mine"]["files"] == ["mine.txt"]
    assert mine["bytes_disk"] == (tmp_path / "maps" / "mine.txt").stat().st_size
    assert "mine" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_frames_without_pose_and_teleports_are_skipped_and_counted(scene, tmp_path):
    from semmap.formats.trajectory import write_tum
    from semmap.types import Trajectory

    stamps, poses = [], []
    for i, f in enumerate(scene.frames):
        if i in (5, 6):
            continue  # the tracker lost these frames
        T = f.T_wc.clone()
        if i == 20:
            T[:3, 3] += torch.tensor([3.0, 0.0, 0.0], dtype=T.dtype)  # a teleport
        stamps.append(f.timestamp)
        poses.append(T)
    path = tmp_path / "traj.txt"
    write_tum(path, Trajectory(torch.tensor(stamps), torch.stack(poses)))
    report = build(scene, tmp_path / "out", "poses=file", f"poses.path={path}", "map.methods=[single_view,bayes]",
                   "map.resolutions=[0.08]", "map.keyframe_every=6", "task.figures=false", "task.export=false",
                   "task.heldout_frames=3", "task.inference_eval_frames=3")
    skipped = report["per_scene"][SCENE]["skipped"]
    assert skipped == {"no_pose": 2, "teleport": 1}
    assert report["frames"]["skipped_no_pose"] == 2 and report["frames"]["skipped_teleport"] == 1
    assert report["methods"]["bayes_0.08"]["overall_acc"] > 0.9  # the jump did not reach the map
    pixels = report["per_scene"][SCENE]["pixels"]
    assert pixels["no_depth"] > 0 and pixels["used"] > 0


def test_bad_input_is_refused_with_one_line(tmp_path):
    result = subprocess.run([sys.executable, "evaluate.py", "task=maps", "data=synthetic", SYNTHETIC_OVERRIDE, f"task.scenes=[{SCENE}]",
                             "labels=files", f"output_dir={tmp_path / 'o'}"],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr[-1500:]
    assert "labels.path" in result.stderr and "Traceback" not in result.stderr, result.stderr[-1500:]


@pytest.mark.parametrize("overrides, needle", [(["labels=segmenter"], "ckpt_path"),
                                               (["map.methods=[tsdf]"], "unknown method"),
                                               (["map.crop=2"], "map.crop"), (["map.skip=0"], "map.skip"),
                                               (["map.resolutions=[-0.1]"], r"map.resolutions=\[-0.1\]: must be"),
                                               (["map.resolutions=[abc]"], r"map.resolutions=\[abc\]: must be"),
                                               (["map.max_jump_m=far"], "map.max_jump_m=far: must be a number")])
def test_bad_settings_are_refused(scene, tmp_path, overrides, needle):
    from semmap.errors import SemmapError

    with pytest.raises(SemmapError, match=needle):
        build(scene, tmp_path, "map.methods=[single_view,bayes]", "map.resolutions=[0.08]", *overrides)


@pytest.mark.slow
def test_unnormalised_prediction_files_are_refused(scene, tmp_path):
    from semmap.errors import SemmapError

    folder = tmp_path / "labels" / SCENE
    folder.mkdir(parents=True)
    for f in scene.frames:
        np.save(folder / f"{f.frame_id}.npy", np.full((21, *SIZE), 0.1, dtype=np.float32))
    with pytest.raises(SemmapError, match=r"\.npy.*sum to one"):
        build(scene, tmp_path / "out", "labels=files", f"labels.path={tmp_path / 'labels'}",
              "map.methods=[single_view]", "task.figures=false")
    assert not (tmp_path / "out" / "maps").exists()


@pytest.mark.slow
def test_maps_in_nyu40_are_the_scannet20_maps_in_nyu_ids(scene, tmp_path):
    """classes=nyu40 on ScanNet-layout data (its nyu40id column): the same maps, voxel for voxel, in NYU's ids and
    colours; the 2D scores in 41 classes."""
    from plyfile import PlyData

    from semmap.class_sets import NYU40
    from semmap.classes import nyu40_to_class_lut
    from semmap.data.synthetic import SyntheticScenes

    nyu = SyntheticScenes(num_scenes=TEST_SCENES, scenes=[SCENE], image_size=SIZE, progress=False, classes="nyu40")
    assert nyu.classes == "nyu40"
    nyu_scene = CachedScene([nyu[i] for i in range(len(nyu))])
    nyu_scene.classes = "nyu40"
    lut = torch.from_numpy(nyu40_to_class_lut(41))
    assert int(nyu_scene[0].label.max()) > 20 and torch.equal(lut[nyu_scene[0].label], scene[0].label)
    args = ["labels=gt", "poses=gt", "map.methods=[single_view,bayes]", "map.resolutions=[0.08]",
            "map.keyframe_every=6", "task.figures=true", "task.inference_eval_frames=3", "task.heldout_frames=3",
            "task.gt_every=8"]
    runs = {}
    for name, data, extra in (("scannet20", scene, []), ("nyu40", nyu_scene, ["classes=nyu40"])):
        runs[name] = build(data, tmp_path / name, *args, *extra)
    ours, ref = runs["nyu40"], runs["scannet20"]
    assert ours["classes"] == "nyu40" and ref["classes"] == "scannet20"
    state = ours["per_scene"][SCENE]["scores_2d"]["bayes_0.08"]["inference"]
    assert 21 < len(state["confusion"]) <= NYU40.num_classes  # grown to the largest NYU id the scene holds
    for key in ("single_view", "bayes_0.08"):
        for metric in ("overall_acc", "mean_class_acc", "miou", "coverage", "acc_3d", "elements"):
            assert ours["methods"][key][metric] == pytest.approx(ref["methods"][key][metric], abs=1e-9), (key, metric)
    # the exported voxels: the same, in NYU's ids and colours
    plys = {name: PlyData.read(str(tmp_path / name / "maps" / "bayes_0.08.ply"))["vertex"] for name in runs}
    labels = np.asarray(plys["nyu40"]["label"]).astype(np.int64)
    assert labels.max() > 20 and labels.min() >= 1
    assert (lut.numpy()[labels] == np.asarray(plys["scannet20"]["label"])).all()
    colours = np.stack([np.asarray(plys["nyu40"][c]) for c in ("red", "green", "blue")], axis=1)
    assert (colours == NYU40.palette[labels]).all()
    assert (tmp_path / "nyu40" / "maps_top.png").stat().st_size > 5000


def test_maps_refuse_a_class_set_the_data_is_not_labelled_in(scene, tmp_path):
    from semmap.errors import ConfigError

    with pytest.raises(ConfigError, match="is labelled in scannet20, so maps of nyu40 cannot be scored"):
        build(scene, tmp_path, "labels=gt", "poses=gt", "classes=nyu40", "map.methods=[single_view]")
    result = run_main("evaluate.py", ["task=maps", SYNTHETIC_OVERRIDE, "classes=ade20k", "labels=gt",
                                      f"output_dir={tmp_path / 'ade'}"])
    assert result.code == 2 and "Traceback" not in result.stderr
    assert "nyu40id column: classes=scannet20 (the 40 mapped to 20) or classes=nyu40, not classes=ade20k" in result.stderr
