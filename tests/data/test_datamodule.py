"""Training transforms and the DataModule: splits by scene, class frequencies, batches."""

import pytest
import torch

from semmap.classes import NUM_CLASSES
from semmap.data.datamodule import RGBDDataModule, split_scenes
from semmap.data.transforms import TrainAugment, normalize_rgbd, random_crop, rescale, window_around
from semmap.errors import ConfigError


def test_normalize_rgbd_maps_to_minus_one_one():
    rgb = torch.tensor([0.0, 0.5, 1.0]).view(3, 1, 1).expand(3, 2, 2)
    depth = torch.tensor([[0.0, 5.0], [10.0, 20.0]])[None]
    x = normalize_rgbd(rgb, depth, max_depth=10.0)
    assert x.shape == (4, 2, 2)
    assert x[:3, 0, 0].tolist() == [-1.0, 0.0, 1.0]
    assert x[3].tolist() == [[-1.0, 0.0], [1.0, 1.0]]  # clipped at max_depth


def test_rescale_and_crop_keep_labels_aligned_and_pad_with_unlabelled():
    label = torch.arange(12 * 16).reshape(12, 16) % NUM_CLASSES
    rgb = (label.float() / 20).expand(3, 12, 16).clone()
    depth = label.float()[None]
    r, d, lab = rescale(rgb, depth, label, 0.5)
    assert lab.shape == (6, 8) and d.shape == (1, 6, 8)
    assert torch.equal(d[0], lab.float())  # nearest for both depth and label
    r, d, lab = random_crop(rgb, depth, label, (20, 24), generator=torch.Generator().manual_seed(0))
    assert lab.shape == (20, 24)
    assert int((lab == 0).sum()) >= 20 * 24 - 12 * 16  # the padding is unlabelled
    assert float(d[0][12:].abs().sum()) == 0.0


def test_train_augment_shapes_and_area_range():
    aug = TrainAugment(crop_size=(224, 224), scale_area=(0.25, 1.0), max_depth=10.0)
    g = torch.Generator().manual_seed(1)
    rgb, depth = torch.rand(3, 480, 640), torch.rand(1, 480, 640) * 5
    label = torch.randint(0, NUM_CLASSES, (480, 640))
    for _ in range(5):
        x, y = aug(rgb, depth, label, generator=g)
        assert x.shape == (4, 224, 224) and y.shape == (224, 224)
        assert x.min() >= -1 and x.max() <= 1 and y.dtype == torch.int64
    with pytest.raises(ConfigError):
        TrainAugment(scale_area=(0.0, 1.0))


def test_train_augment_resizes_the_window_it_cuts():
    # a frame of vertical stripes 8 px wide: at area 0.25 (factor 0.5) a 16 px crop spans a 32 px window
    label = (torch.arange(64) // 8 % 2 + 1).expand(48, 64).clone()
    rgb, depth = label.float().expand(3, 48, 64) / 2, label.float()[None]
    aug = TrainAugment(crop_size=(16, 16), scale_area=(0.25, 0.25), flip=False, max_depth=10.0)
    x, y = aug(rgb, depth, label, generator=torch.Generator().manual_seed(3))
    runs = (y[0, 1:] != y[0, :-1]).sum()  # stripes 4 px wide in the crop: 3 or 4 changes along a row
    assert y.shape == (16, 16) and int(runs) in (3, 4)
    assert torch.equal(((x[3] + 1) / 2 * 10).round().long(), y)  # depth (nearest) stays aligned with the labels


def test_window_around_holds_a_pixel_of_a_drawn_class():
    label = torch.ones(60, 80, dtype=torch.long)
    label[50, 70] = 9  # one pixel of a rare class
    g = torch.Generator().manual_seed(0)
    hits = 0
    for _ in range(200):
        top, left = window_around(label, (20, 20), g)
        assert 0 <= top <= 40 and 0 <= left <= 60
        hits += top <= 50 < top + 20 and left <= 70 < left + 20
    assert 70 <= hits <= 130  # classes drawn uniformly: about half the windows hold the single pixel
    assert window_around(torch.zeros(10, 10, dtype=torch.long), (4, 4), g) is None  # nothing labelled


def test_class_focus_shows_rare_classes_more_often():
    label = torch.full((120, 160), 2, dtype=torch.long)
    label[100:104, 10:14] = 11  # 16 of 19200 pixels
    rgb, depth = torch.rand(3, 120, 160), torch.rand(1, 120, 160)
    seen = {}
    for focus in (0.0, 1.0):
        aug = TrainAugment(crop_size=(32, 32), scale_area=(1.0, 1.0), max_depth=1.0, class_focus=focus)
        g = torch.Generator().manual_seed(1)
        seen[focus] = sum(bool((aug(rgb, depth, label, generator=g)[1] == 11).any()) for _ in range(200))
    assert seen[0.0] < 30 and seen[1.0] > 80
    with pytest.raises(ConfigError, match="class_focus"):
        TrainAugment(class_focus=1.5)


def test_split_scenes_is_deterministic_and_disjoint():
    splits = split_scenes([f"s{i}" for i in range(10)], 0.2, 0.2)
    assert splits == {"train": [f"s{i}" for i in range(6)], "val": ["s6", "s7"], "test": ["s8", "s9"]}
    assert split_scenes(["c", "a", "b"], 0.2, 0.2) == {"train": ["a"], "val": ["b"], "test": ["c"]}
    with pytest.raises(ConfigError, match="cannot split 2 scene"):
        split_scenes(["a", "b"], 0.5, 0.5)


def test_datamodule_on_synthetic(synthetic):
    dm = RGBDDataModule(synthetic, batch_size=4, max_depth=10.0, train_samples_per_epoch=8)
    assert dm.splits["train"] == synthetic.scenes[:3]
    assert dm.splits["val"] == [synthetic.scenes[3]] and dm.splits["test"] == [synthetic.scenes[4]]
    freq = dm.class_frequencies()
    assert freq.shape == (NUM_CLASSES,) and freq[0] == 0 and abs(float(freq.sum()) - 1) < 1e-6
    batch = next(iter(dm.train_dataloader()))
    assert batch["rgbd"].shape == (4, 4, 224, 224) and batch["label"].shape == (4, 224, 224)
    val = next(iter(dm.val_dataloader()))
    assert val["rgbd"].shape == (1, 4, 480, 640) and val["rgb"].shape == (1, 3, 480, 640)


def test_datamodule_explicit_splits(synthetic):
    scenes = synthetic.scenes
    dm = RGBDDataModule(synthetic, splits={"train": scenes[:2], "val": scenes[2:3], "test": scenes[3:]})
    assert dm.splits["test"] == scenes[3:]
    with pytest.raises(ConfigError, match="unknown scene"):
        RGBDDataModule(synthetic, splits={"train": ["nope"], "val": scenes[:1], "test": scenes[1:2]}).frames("train")
