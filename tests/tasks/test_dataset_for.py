"""dataset_for: a task that names its scenes builds the synthetic data for those alone (a fresh machine renders
only them), and says which key named a scene the data lacks."""

from __future__ import annotations

import pytest

from conftest import shared_path
from helpers import compose_cfg
from semmap.errors import ConfigError, UnknownScenes
from semmap.tasks.semslam_online import scene_frames
from semmap.tasks.splits import dataset_for

SMALL = ["data.num_scenes=3", "data.frames_per_scene=2"]


def rendered(root) -> list[str]:
    """The scene folders the synthetic generator has written under root (any cache version's folder)."""
    return sorted(p.name for p in root.glob("*/scene*") if p.is_dir())


def test_named_scene_alone_is_rendered(tmp_path):
    cfg = compose_cfg("evaluate", [*SMALL, f"data.root={tmp_path / 'cache'}"], tmp_path / "out")
    dataset = dataset_for(cfg.data, ["scene0002_00"], "task.scenes")
    assert dataset.scenes == ["scene0002_00"]
    assert len(dataset) == 2
    assert rendered(tmp_path / "cache") == ["scene0002_00"]


def test_semslam_scene_renders_only_that_scene(tmp_path):
    cfg = compose_cfg("evaluate", ["task=semslam", "task.scene=scene0001_00", *SMALL,
                                   f"data.root={tmp_path / 'cache'}"], tmp_path / "out")
    scene, frames, indices = scene_frames(cfg)
    assert scene == "scene0001_00" and indices == [0, 1]
    assert {f.scene for f in (frames[i] for i in indices)} == {"scene0001_00"}
    assert rendered(tmp_path / "cache") == ["scene0001_00"]


def test_unknown_scene_names_the_task_key(tmp_path):
    cfg = compose_cfg("evaluate", [*SMALL, f"data.root={tmp_path / 'cache'}"], tmp_path / "out")
    with pytest.raises(ConfigError, match=r"^task\.scene: scene0099_00 is not among the 3 synthetic scenes "
                                          r"\(scene0000_00 \.\. scene0002_00\)$"):
        dataset_for(cfg.data, "scene0099_00", "task.scene")
    with pytest.raises(ConfigError, match=r"^task\.scenes: scene0007_00, scene0009_00 are not among the 3"):
        dataset_for(cfg.data, ["scene0001_00", "scene0007_00", "scene0009_00"], "task.scenes")
    assert rendered(tmp_path / "cache") == []


def test_data_scenes_win_and_no_names_build_every_scene(tmp_path):
    root = tmp_path / "cache"
    cfg = compose_cfg("evaluate", [*SMALL, f"data.root={root}", "data.scenes=[scene0000_00]"], tmp_path / "out")
    assert dataset_for(cfg.data, ["scene0001_00"], "task.scenes").scenes == ["scene0000_00"]
    cfg = compose_cfg("evaluate", [*SMALL, f"data.root={root}"], tmp_path / "out")
    assert dataset_for(cfg.data, None, "task.scenes").scenes == ["scene0000_00", "scene0001_00", "scene0002_00"]
    assert rendered(root) == ["scene0000_00", "scene0001_00", "scene0002_00"]


def test_real_frames_are_built_whole(tmp_path):
    """A flat 7-Scenes folder is one scene named after the folder, not a subfolder: named, it is still found."""
    root = shared_path("7scenes_tsdf_fusion_python", "data")
    cfg = compose_cfg("evaluate", ["data=frames", f"data.root={root}"], tmp_path / "out")
    dataset = dataset_for(cfg.data, ["data"], "task.scenes")
    assert dataset.scenes == ["data"] and len(dataset) == 50


def test_maps_task_builds_only_its_named_scenes(tmp_path, monkeypatch):
    from semmap.tasks import maps

    built = {}
    monkeypatch.setattr(maps, "build_and_evaluate", lambda cfg, dataset, out: built.setdefault("scenes", dataset.scenes))
    cfg = compose_cfg("evaluate", ["task=maps", "task.scenes=[scene0002_00]", *SMALL, f"data.root={tmp_path / 'c'}"],
                      tmp_path / "out")
    maps.run(cfg, tmp_path / "out")
    assert built["scenes"] == ["scene0002_00"] and rendered(tmp_path / "c") == ["scene0002_00"]


def test_other_errors_of_the_data_pass_through_unrenamed(tmp_path):
    """Only unknown scene names are put under the task's key; any other error of the data keeps its own words."""
    cfg = compose_cfg("evaluate", [*SMALL, f"data.root={tmp_path / 'c'}", "data.dataset.classes=bogus"], tmp_path / "o")
    with pytest.raises(Exception) as caught:
        dataset_for(cfg.data, "scene0001_00", "task.scene")
    assert not isinstance(caught.value, UnknownScenes) and "task.scene" not in str(caught.value)
    assert isinstance(caught.value.__cause__, ConfigError) and "not classes=bogus" in str(caught.value.__cause__)
