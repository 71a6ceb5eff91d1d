"""The embedded synthetic scenes: layout on disk, determinism, geometry, labels and trackable texture."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from semmap.classes import CLASS_ID, NUM_CLASSES
from semmap.data.synthetic import SyntheticScenes, generate_scenes
from semmap.data.synthetic.generate import default_cache_dir
from semmap.errors import ConfigError
from semmap.geometry.se3 import is_rigid

from helpers import reprojection_residual


def test_written_in_scannet_layout_and_read_back(synthetic):
    assert synthetic.name == "synthetic"
    assert len(synthetic.scenes) == 5 and len(synthetic) == 5 * 36
    scene_dir = synthetic.root / synthetic.scenes[0]
    for sub in ("color", "depth", "pose", "intrinsic", "label-filt"):
        assert (scene_dir / sub).is_dir()
    colour = cv2.imread(str(scene_dir / "color" / "0.jpg"))
    assert colour.shape == (480, 640, 3)
    colour_K = np.loadtxt(scene_dir / "intrinsic" / "intrinsic_color.txt")
    depth_K = np.loadtxt(scene_dir / "intrinsic" / "intrinsic_depth.txt")
    assert colour_K[0, 0] < depth_K[0, 0]  # a camera of its own with a wider view, registered to depth on loading
    depth = cv2.imread(str(scene_dir / "depth" / "0.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    frame = synthetic[0]
    assert frame.rgb.shape == (3, 480, 640) and frame.label.shape == (480, 640)


def test_frames_are_consistent_rigid_and_labelled(synthetic):
    frames = [synthetic[i] for i in synthetic.frame_indices(synthetic.scenes[1])]
    assert is_rigid(torch.stack([f.T_wc for f in frames]), tol=1e-6)
    steps = torch.stack([b.T_wc[:3, 3] - a.T_wc[:3, 3] for a, b in zip(frames, frames[1:])]).norm(dim=1)
    assert 0.015 < float(steps.mean()) < 0.05  # a hand-held pace
    # exact poses: depth of one frame lands on another within the sensor noise
    assert np.median(reprojection_residual(frames[10], frames[0])) < 0.01
    for frame in frames[::10]:
        assert int(frame.label.min()) >= 0 and int(frame.label.max()) < NUM_CLASSES
        valid = float((frame.depth > 0).float().mean())
        assert 0.8 < valid < 0.999  # realistic dropouts


def test_scenes_cover_most_classes(synthetic):
    present = set()
    for i in range(0, len(synthetic), 6):
        present |= set(synthetic[i].label.unique().tolist())
    assert {CLASS_ID[n] for n in ("wall", "floor", "chair", "table", "door", "bookshelf")} <= present
    assert len(present - {0}) >= 15


def test_enough_orb_keypoints_to_track(synthetic):
    orb = cv2.ORB_create(nfeatures=2000)
    counts = []
    for i in range(0, len(synthetic), 15):
        gray = cv2.cvtColor((synthetic[i].rgb.permute(1, 2, 0).numpy() * 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
        counts.append(len(orb.detect(gray, None)))
    assert min(counts) >= 300, counts


def test_generation_is_seeded_and_reproducible(tmp_path):
    a = generate_scenes(tmp_path / "a", num_scenes=1, frames_per_scene=2, seed=7, progress=False)
    b = generate_scenes(tmp_path / "b", num_scenes=1, frames_per_scene=2, seed=7, progress=False)
    c = generate_scenes(tmp_path / "c", num_scenes=1, frames_per_scene=2, seed=8, progress=False)
    for rel in ("scene0000_00/depth/1.png", "scene0000_00/label-filt/1.png", "scene0000_00/color/1.jpg",
                "scene0000_00/pose/1.txt"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes()
    assert (a / "scene0000_00/pose/1.txt").read_bytes() != (c / "scene0000_00/pose/1.txt").read_bytes()
    # a second call finds the cache instead of rendering again; asking for more renders only the new scene
    stamp = (a / "scene0000_00" / "COMPLETE").stat().st_mtime_ns
    assert generate_scenes(tmp_path / "a", num_scenes=2, frames_per_scene=2, seed=7, progress=False) == a
    assert (a / "scene0000_00" / "COMPLETE").stat().st_mtime_ns == stamp
    assert (a / "scene0001_00" / "COMPLETE").is_file()
    assert not list(a.glob(".*partial*"))
    ds = SyntheticScenes(root=tmp_path / "a", num_scenes=1, frames_per_scene=2, seed=7, progress=False)
    assert len(ds) == 2 and ds.scenes == ["scene0000_00"]  # the second cached scene is not part of this set
    with pytest.raises(ConfigError, match=r"^data\.scenes: scene0001_00 is not among the 1 synthetic scenes"):
        SyntheticScenes(root=tmp_path / "a", num_scenes=1, frames_per_scene=2, seed=7, scenes=["scene0001_00"])
    # picked scenes are the only ones rendered, and they are the scenes a full set renders
    picked = SyntheticScenes(root=tmp_path / "d", num_scenes=3, frames_per_scene=2, seed=7, scenes=["scene0001_00"],
                             progress=False)
    d = tmp_path / "d" / a.name
    assert picked.scenes == ["scene0001_00"] and len(picked) == 2
    assert sorted(p.name for p in d.glob("scene*")) == ["scene0001_00"]
    for rel in ("scene0001_00/depth/1.png", "scene0001_00/label-filt/1.png", "scene0001_00/pose/1.txt"):
        assert (d / rel).read_bytes() == (a / rel).read_bytes()
    with pytest.raises(ValueError, match="not among the 3 synthetic scenes"):
        generate_scenes(tmp_path / "d", num_scenes=3, frames_per_scene=2, seed=7, only=["scene0007_00"])


def test_interrupted_render_leaves_no_scene(tmp_path, monkeypatch):
    import semmap.data.synthetic.generate as gen

    def crash(folder, *args, **kwargs):
        (folder / "color").mkdir(parents=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(gen, "render_scene", crash)
    with pytest.raises(KeyboardInterrupt):
        generate_scenes(tmp_path, num_scenes=1, frames_per_scene=2, seed=3, progress=False)
    folder = next(tmp_path.iterdir())
    assert not (folder / "scene0000_00").exists()
    monkeypatch.undo()
    generate_scenes(tmp_path, num_scenes=1, frames_per_scene=2, seed=3, progress=False)
    assert (folder / "scene0000_00" / "COMPLETE").is_file() and not list(folder.glob(".*partial*"))


def test_default_split_holds_every_room_kind_in_val_and_test():
    """The default 15 rooms split in runs of five (split_group): every kind in train, val and test alike."""
    from semmap.data.datamodule import split_scenes
    from semmap.data.synthetic.generate import scene_names
    from semmap.data.synthetic.layout import ROOM_KINDS

    kinds = list(ROOM_KINDS)
    order = np.random.default_rng(0).permutation(len(kinds))  # generate_scenes' kind of scene k: k % 5
    kind = {name: kinds[order[k % len(kinds)]] for k, name in enumerate(scene_names(15))}
    splits = split_scenes(scene_names(15), 0.2, 0.2, group=5)
    assert splits == {"train": scene_names(5), "val": scene_names(10)[5:], "test": scene_names(15)[10:]}
    for scenes in splits.values():
        assert sorted(kind[s] for s in scenes) == sorted(kinds)
    # fewer than three runs: split scene by scene as before (the tests' five rooms: 3 / 1 / 1)
    assert split_scenes(scene_names(5), 0.2, 0.2, group=5) == split_scenes(scene_names(5), 0.2, 0.2)
    assert split_scenes(scene_names(5), 0.2, 0.2, group=5)["test"] == ["scene0004_00"]
    # twenty rooms: four runs, one each for val and test
    assert split_scenes(scene_names(20), 0.2, 0.2, group=5)["test"] == scene_names(20)[15:]


def test_cached_training_frames_match_decoding_each_time(synthetic):
    """cache_frames keeps the decoded frames: exactly the crops of reading the files every time."""
    from semmap.data.datamodule import RGBDDataModule, SegmentationView

    dm = RGBDDataModule(synthetic, batch_size=2, max_depth=10.0, cache_frames=True, eval_every_n=20)
    frames = dm.frames("train")
    cached = SegmentationView(frames, dm.augment, 10.0, cache=True)
    plain = SegmentationView(frames, dm.augment, 10.0)
    for index in (0, 7, 0):  # the second 0 comes from the cache
        torch.manual_seed(index)
        a = cached[index]
        torch.manual_seed(index)
        b = plain[index]
        assert torch.equal(a["label"], b["label"])
        assert torch.equal(a["rgbd"], b["rgbd"])
    assert set(cached._cache) == {0, 7}
    assert dm.train_dataloader().dataset is dm.train_dataloader().dataset  # one cache for every epoch's loader
    assert len(dm.val_dataloader().dataset) == len(range(0, len(dm.frames("val")), 20))  # every 20th (one val scene)


def test_a_script_without_a_main_guard_stops_with_a_message_instead_of_hanging(tmp_path):
    """The renderer's spawned workers re-import the main script; one that renders at import would make them wait on
    the lock their parent holds while it waits for them."""
    import subprocess
    import sys

    script = tmp_path / "render_at_import.py"
    script.write_text("import os\nos.cpu_count = lambda: 2  # two scenes, two worker processes\n"
                      "from semmap.data.synthetic import generate_scenes\n"
                      f"generate_scenes({str(tmp_path / 'cache')!r}, num_scenes=2, frames_per_scene=2, progress=False)\n")
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert run.returncode != 0
    assert 'if __name__ == "__main__":' in run.stderr


def test_the_cache_folder_is_semmap_cache_and_an_empty_value_counts_as_unset(monkeypatch, tmp_path):
    monkeypatch.setenv("SEMMAP_CACHE", str(tmp_path))
    assert default_cache_dir() == tmp_path
    monkeypatch.setenv("SEMMAP_CACHE", "")  # not the working folder
    assert default_cache_dir() == Path.home() / ".cache" / "semmap"
