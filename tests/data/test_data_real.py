"""The loaders on the real RGB-D data in ../shared/data: values as the provenance files state them."""

import numpy as np
import pytest
import torch

from semmap.classes import NUM_CLASSES
from semmap.data.frames import FramesDataset, RedwoodDataset
from semmap.data.nyu import NYUDataset
from semmap.data.replica import ReplicaDataset
from semmap.data.scannet import ScanNetDataset, read_label_tsv
from semmap.data.tum import TUMDataset
from semmap.geometry.se3 import is_rigid

from conftest import shared_path
from helpers import reprojection_residual


def depth_range(frame):
    valid = frame.depth[frame.depth > 0]
    return float(valid.min()), float(valid.max())


def test_seven_scenes_frames(seven_scenes):
    assert len(seven_scenes) == 50 and seven_scenes.scenes == ["data"]
    frame = seven_scenes[0]
    assert frame.rgb.shape == (3, 480, 640) and frame.depth.shape == (1, 480, 640)
    assert torch.allclose(frame.K, torch.tensor([[585.0, 0, 320], [0, 585.0, 240], [0, 0, 1]], dtype=torch.float64))
    lo, hi = depth_range(frame)
    assert 0.7 < lo < 1.5 and 2.0 < hi < 3.6
    poses = torch.stack([f.T_wc for f in seven_scenes])
    assert is_rigid(poses, tol=1e-3)  # stored with 7-8 digits: orthonormal to about 2e-4
    path = (poses[1:, :3, 3] - poses[:-1, :3, 3]).norm(dim=1).sum()
    assert 0.18 < float(path) < 0.22  # provenance: about 0.196 m over the 50 frames
    # poses are camera-to-world with OpenCV axes: frame 49 re-projects onto frame 0 within a centimetre
    assert np.median(reprojection_residual(seven_scenes[49], seven_scenes[0])) < 0.012


def test_3dmatch_frames():
    ds = FramesDataset(shared_path("3dmatch_sun3d_nvblox", "3dmatch"))
    assert len(ds) == 5 and [r.frame_id for r in ds.records][-1] == "frame-000422"
    frame = ds[0]
    assert frame.K[0, 0].item() == pytest.approx(570.342205) and frame.K[0, 2].item() == 320.0
    lo, hi = depth_range(frame)
    assert 1.2 < lo and hi < 8.0
    assert is_rigid(torch.stack([f.T_wc for f in ds]), tol=1e-3)


def test_replica_nice_slam_export():
    ds = ReplicaDataset(shared_path("replica_office0_nvblox", "replica"))
    assert len(ds) == 4 and ds.scenes == ["office0"]
    frame = ds[0]
    assert frame.rgb.shape == (3, 680, 1200)
    assert frame.K.tolist() == [[600.0, 0, 599.5], [0, 600.0, 339.5], [0, 0, 1]]
    lo, hi = depth_range(frame)
    assert 1.0 < lo < 1.2 and 3.5 < hi < 3.7  # depth PNG / 6553.5
    assert is_rigid(torch.stack([f.T_wc for f in ds]), tol=1e-5)
    assert np.median(reprojection_residual(ds[3], ds[0])) < 0.002  # renders: sub-millimetre


def test_redwood_sequence():
    ds = RedwoodDataset(shared_path("open3d_rgbd_test_data", "examples", "test_data", "RGBD"))
    assert len(ds) == 5
    frame = ds[4]
    assert frame.K[0, 0].item() == 525.0 and frame.K[0, 2].item() == 319.5
    lo, hi = depth_range(frame)
    assert 0.9 < lo and hi < 2.8
    assert is_rigid(torch.stack([f.T_wc for f in ds]), tol=1e-3)
    assert np.median(reprojection_residual(ds[4], ds[0])) < 0.02


def test_redwood_camera_json_matches_default():
    root = shared_path("open3d_rgbd_test_data", "examples", "test_data")
    ds = RedwoodDataset(root / "RGBD", camera_file=str(root / "camera_primesense.json"))
    assert ds.camera == (525.0, 525.0, 319.5, 239.5)


def test_nyu_labels_map_to_the_20_classes():
    ds = NYUDataset(shared_path("nyudv2_multitask_refinenet"))
    assert len(ds) == 2
    by_id = {f.frame_id: f for f in ds}
    # 000433 holds nyu40 ids 1,2,9,11,22,38,39,40: wall, floor, window, picture, otherfurniture; the rest unlabelled
    assert set(by_id["000433"].label.unique().tolist()) == {0, 1, 2, 9, 11, 20}
    assert set(by_id["000464"].label.unique().tolist()) == {0, 1, 2, 6, 7, 11, 20}
    lo, hi = depth_range(by_id["000433"])
    assert 1.4 < lo and hi < 6.0  # /5000


def test_scannet_tsv_maps_raw_ids_through_nyu40():
    lut = read_label_tsv(shared_path("scannet_meta", "scannetv2-labels.combined.tsv"))
    assert lut[1] == 1  # wall
    assert lut[2] == 5  # chair -> nyu40 5 -> class 5
    assert lut[3] == 2  # floor
    assert lut[15] == 11  # picture
    assert lut[41] == 0  # ceiling (nyu40 22) is not a benchmark class
    assert lut[56] == 20  # trash can -> otherfurniture
    assert lut.max() < NUM_CLASSES


def test_scannet_registers_colour_and_labels_and_skips_lost_poses(scannet_root, seven_scenes, caplog):
    with caplog.at_level("WARNING"):
        ds = ScanNetDataset(scannet_root)
    assert len(ds) == 3 and ds.skipped["invalid_pose"] == 1
    assert "skipped 1 frame(s): invalid_pose" in caplog.text
    frame = ds[1]
    original = seven_scenes[5]
    assert frame.rgb.shape == (3, 480, 640)
    # colour went up to 1296x968 and came back through the two intrinsics
    assert float((frame.rgb - original.rgb).abs().mean()) < 0.02
    expected = torch.where(original.depth[0] >= 1.5, 1, 5)  # raw 1 wall -> 1, raw 2 chair -> 5
    assert float((frame.label == expected).float().mean()) > 0.99
    assert torch.equal(frame.depth, torch.round(original.depth * 1000) / 1000)


def test_tum_associates_colour_depth_and_ground_truth(tum_root):
    ds = TUMDataset(tum_root)
    assert len(ds) == 3 and ds.skipped["no_matching_rgb"] == 1
    frame = ds[0]
    assert frame.K[0, 0].item() == 517.3  # freiburg1 camera, from the sequence name
    assert float(frame.depth[frame.depth > 0].median()) == pytest.approx(2.42, abs=0.05)  # /5000
    assert frame.T_wc is not None and is_rigid(frame.T_wc)
    # the colour image's timestamp (depth is 4 ms later here), as ORB-SLAM2 and the TUM tools stamp frames
    assert abs(frame.timestamp - 1305031102.175304) < 1e-6 and frame.frame_id == "1305031102.175304"
    assert ds.records[0].files["depth"].name == "1305031102.179304.png"


def test_tum_frames_take_the_colour_timestamp_and_its_ground_truth_pose(tum_root, tmp_path):
    import shutil

    seq = tmp_path / "rgbd_dataset_freiburg1_xyz"
    shutil.copytree(next(tum_root.iterdir()), seq)
    rgb = [line.split() for line in (seq / "rgb.txt").read_text().splitlines() if not line.startswith("#")]
    depth = [line.split() for line in (seq / "depth.txt").read_text().splitlines() if not line.startswith("#")]
    # depth 15 ms after colour; ground truth at both instants, x = k at the colour's, x = k + 0.5 at the depth's
    (seq / "depth.txt").write_text("".join(f"{float(t) + 0.015:.6f} {d[1]}\n" for (t, _), d in zip(rgb, depth)))
    gt = []
    for k, (t, _) in enumerate(rgb):
        gt += [f"{float(t):.6f} {k} 0 0 0 0 0 1", f"{float(t) + 0.015:.6f} {k + 0.5} 0 0 0 0 0 1"]
    (seq / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    ds = TUMDataset(seq)
    assert len(ds) == 3
    for k, record in enumerate(ds.records):
        assert record.timestamp == pytest.approx(float(rgb[k][0]), abs=1e-9) and record.frame_id == rgb[k][0]
        assert record.T_wc[0, 3] == k  # the pose at the colour image's time, not the depth image's


def test_image_size_resizes_frames_and_scales_intrinsics(seven_scenes):
    ds = FramesDataset(seven_scenes.root, image_size=[240, 320])
    frame = ds[0]
    assert frame.rgb.shape == (3, 240, 320) and frame.depth.shape == (1, 240, 320)
    assert frame.K[0, 0].item() == pytest.approx(292.5) and frame.K[0, 2].item() == pytest.approx(159.75)
    # a resized frame still re-projects onto another resized frame
    assert np.median(reprojection_residual(ds[49], ds[0])) < 0.015


def test_every_n_subsamples(seven_scenes):
    ds = FramesDataset(seven_scenes.root, every_n=10)
    assert [r.frame_id for r in ds.records] == [f"frame-{i:06d}" for i in range(0, 50, 10)]


def test_scannet_registers_depth_sized_labels_of_an_offset_colour_camera(tmp_path, seven_scenes):
    """Colour and labels at 640x480 but in a colour camera whose principal point sits 12 px to the right of
    the depth camera's: both come back onto the depth grid, together."""
    import shutil

    import cv2

    frame = seven_scenes[0]
    folder = tmp_path / "scene0000_00"
    for sub in ("color", "depth", "pose", "intrinsic", "label-filt"):
        (folder / sub).mkdir(parents=True)
    K_d = frame.K.numpy().astype(np.float64)
    K_c = K_d.copy()
    K_c[0, 2] += 12
    for name, K in (("intrinsic_color.txt", K_c), ("intrinsic_depth.txt", K_d)):
        M = np.eye(4)
        M[:3, :3] = K
        np.savetxt(folder / "intrinsic" / name, M)
    stripes = np.where((np.arange(640) // 8) % 2 == 0, 1, 2).astype(np.uint16)[None].repeat(480, 0)
    shifted = np.zeros_like(stripes)
    shifted[:, 12:] = stripes[:, :-12]  # the colour camera sees depth pixel u at u + 12
    rgb = (frame.rgb.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
    rgb_c = np.zeros_like(rgb)
    rgb_c[:, 12:] = rgb[:, :-12]
    cv2.imwrite(str(folder / "color" / "0.jpg"), cv2.cvtColor(rgb_c, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 98])
    cv2.imwrite(str(folder / "depth" / "0.png"), np.round(frame.depth[0].numpy() * 1000).astype(np.uint16))
    cv2.imwrite(str(folder / "label-filt" / "0.png"), shifted)
    np.savetxt(folder / "pose" / "0.txt", frame.T_wc.numpy())
    shutil.copy(shared_path("scannet_meta", "scannetv2-labels.combined.tsv"), tmp_path / "scannetv2-labels.combined.tsv")
    loaded = ScanNetDataset(tmp_path)[0]
    expected = torch.from_numpy(np.where(stripes == 1, 1, 5))  # raw 1 wall -> 1, raw 2 chair -> 5
    inner = (slice(None), slice(0, 620))  # the colour camera does not see the rightmost 12 depth columns
    assert float((loaded.label[inner] == expected[inner]).float().mean()) > 0.99
    assert float((loaded.rgb[:, :, :620] - frame.rgb[:, :, :620]).abs().mean()) < 0.02


def test_nearest_resizing_keeps_pixel_centres_where_the_intrinsics_put_them():
    """Depth and labels shrunk by 3 take the centre pixel of each 3x3 block: the point the scaled K maps to."""
    from semmap.data.base import resize_frame
    from semmap.data.transforms import rescale
    from semmap.mapping.frames import prediction_grid
    from semmap.types import RGBDFrame

    H, W = 90, 120
    cols = torch.arange(W, dtype=torch.float32)[None].expand(H, W)
    K = torch.tensor([[100.0, 0, 59.5], [0, 100.0, 44.5], [0, 0, 1]])
    frame = RGBDFrame(rgb=torch.zeros(3, H, W), depth=(1 + cols)[None].clone(), K=K,
                      label=(cols.long() % 20) + 1)
    centre_cols = torch.arange(W // 3) * 3 + 1
    for small in (resize_frame(frame, (H // 3, W // 3)), prediction_grid(frame, 1.0, 1 / 3)):
        assert torch.equal(small.depth[0, 0], 1 + centre_cols.float())
        assert torch.equal(small.label[0], centre_cols % 20 + 1)
        assert float(small.K[0, 2]) == pytest.approx((59.5 + 0.5) / 3 - 0.5)  # K's centre of column 0 is source 1
    _, depth, label = rescale(frame.rgb, frame.depth, frame.label, 1 / 3)
    assert torch.equal(depth[0, 0], 1 + centre_cols.float()) and torch.equal(label[0], centre_cols % 20 + 1)
