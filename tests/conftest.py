"""Shared fixtures: the real data in ../shared/data (skipped where absent) and the default synthetic scenes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Tests use the first five synthetic scenes (one room of each kind; the same as the first five of the default ten),
# so a fresh machine renders half as much. Pass TEST_SCENES wherever a test builds the synthetic data itself.
TEST_SCENES = 5
SYNTHETIC_OVERRIDE = f"data.num_scenes={TEST_SCENES}"
SHARED_DATA = Path(os.environ.get("SEMMAP_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a module's tests: the suite shares two cores, where more threads only wait."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data; the calling test is skipped with a clear message when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real test data not found at {path} (set SEMMAP_SHARED_DATA to the shared/data folder)")
    return path


@pytest.fixture(scope="session")
def synthetic():
    """The first five default synthetic scenes (rendered once into the cache on first use)."""
    from semmap.data.synthetic import SyntheticScenes

    return SyntheticScenes(num_scenes=TEST_SCENES, progress=False)


@pytest.fixture(scope="session")
def seven_scenes():
    """50 consecutive real 7-Scenes frames with ground-truth poses."""
    from semmap.data.frames import FramesDataset

    return FramesDataset(shared_path("7scenes_tsdf_fusion_python", "data"))


def write_scannet_scene(root: Path, frames, scene: str = "scene0000_00", colour_size=(968, 1296),
                        invalid_pose_ids=()) -> Path:
    """A ScanNet-layout scene from real frames: colour and labels upsampled to colour_size (H,W) with
    matching intrinsics, raw label ids 1 (wall) for depth >= 1.5 m and 2 (chair) nearer."""
    import cv2
    import numpy as np

    folder = root / scene
    for sub in ("color", "depth", "pose", "intrinsic", "label-filt"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    K_d = frames[0].intrinsics
    K_c = K_d.resized(*colour_size)
    for name, K in (("intrinsic_color.txt", K_c), ("intrinsic_depth.txt", K_d)):
        M = np.eye(4)
        M[:3, :3] = K.K.numpy()
        np.savetxt(folder / "intrinsic" / name, M)
    for i, frame in enumerate(frames):
        rgb = (frame.rgb.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
        rgb_c = cv2.resize(rgb, colour_size[::-1], interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(folder / "color" / f"{i}.jpg"), cv2.cvtColor(rgb_c, cv2.COLOR_RGB2BGR),
                    [cv2.IMWRITE_JPEG_QUALITY, 98])
        depth_mm = np.round(frame.depth[0].numpy() * 1000).astype(np.uint16)
        cv2.imwrite(str(folder / "depth" / f"{i}.png"), depth_mm)
        raw = np.where(frame.depth[0].numpy() >= 1.5, 1, 2).astype(np.uint16)
        raw_c = cv2.resize(raw, colour_size[::-1], interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(str(folder / "label-filt" / f"{i}.png"), raw_c)
        T = np.full((4, 4), -np.inf) if i in invalid_pose_ids else frame.T_wc.numpy()
        np.savetxt(folder / "pose" / f"{i}.txt", T)
    return folder


@pytest.fixture(scope="session")
def scannet_root(tmp_path_factory, seven_scenes):
    """A ScanNet-layout root built from 4 real 7-Scenes frames (the last with an -inf pose) and the real TSV."""
    import shutil

    root = tmp_path_factory.mktemp("scannet")
    write_scannet_scene(root, [seven_scenes[i] for i in (0, 5, 10, 15)], invalid_pose_ids=(3,))
    shutil.copy(shared_path("scannet_meta", "scannetv2-labels.combined.tsv"), root / "scannetv2-labels.combined.tsv")
    return root


@pytest.fixture(scope="session")
def tum_root(tmp_path_factory):
    """A TUM-layout sequence from the real TUM frame (colour, depth /5000) and real freiburg1_xyz ground truth."""
    import shutil

    colour = shared_path("open3d_rgbd_test_data", "examples", "test_data", "RGBD", "other_formats", "TUM_color.png")
    depth = colour.with_name("TUM_depth.png")
    gt = shared_path("evo_tum_trajectories", "test", "data", "freiburg1_xyz-groundtruth.txt")
    seq = tmp_path_factory.mktemp("tum") / "rgbd_dataset_freiburg1_xyz"
    (seq / "rgb").mkdir(parents=True)
    (seq / "depth").mkdir()
    stamps = [1305031102.175304, 1305031102.211214, 1305031102.243211]
    rgb_lines, depth_lines = ["# colour images"], ["# depth maps"]
    for t in stamps:
        shutil.copy(colour, seq / "rgb" / f"{t:.6f}.png")
        shutil.copy(depth, seq / "depth" / f"{t + 0.004:.6f}.png")
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + 0.004:.6f} depth/{t + 0.004:.6f}.png")
    depth_lines.append(f"{stamps[-1] + 5.0:.6f} depth/unmatched.png")  # no colour within 0.02 s
    (seq / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (seq / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    shutil.copy(gt, seq / "groundtruth.txt")
    return seq.parent


@pytest.fixture(scope="session")
def ade20k_root(tmp_path_factory):
    """A small ADEChallengeData2016-layout folder (helpers.write_ade20k): 6 training and 2 validation images."""
    from helpers import write_ade20k

    root = tmp_path_factory.mktemp("ade20k") / "ADEChallengeData2016"
    write_ade20k(root, [(48, 64), (40, 72)])
    return root
