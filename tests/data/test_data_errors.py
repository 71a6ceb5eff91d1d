"""Bad input: each problem is a SemmapError that names the file and says what is wrong."""

import shutil

import cv2
import numpy as np
import pytest

from semmap.data.base import check_every_n, check_image_size
from semmap.data.frames import FramesDataset
from semmap.data.replica import ReplicaDataset
from semmap.data.scannet import ScanNetDataset, read_label_tsv
from semmap.data.tum import TUMDataset
from semmap.errors import ConfigError, DataError
from semmap.formats.timestamps import read_stamped_lines

from conftest import shared_path
from helpers import copy_seven_scenes


@pytest.fixture
def frames_copy(tmp_path):
    return copy_seven_scenes(tmp_path / "seq")


def test_missing_root_is_named(tmp_path):
    with pytest.raises(DataError, match="frames root not found") as info:
        FramesDataset(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(info.value)


def test_image_that_does_not_decode(frames_copy):
    (frames_copy / "frame-000001.color.jpg").write_bytes(b"this is not a jpeg")
    ds = FramesDataset(frames_copy)
    with pytest.raises(DataError, match="does not decode") as info:
        ds[1]
    assert "frame-000001.color.jpg" in str(info.value)


def test_depth_of_wrong_dtype(frames_copy):
    cv2.imwrite(str(frames_copy / "frame-000002.depth.png"), np.zeros((480, 640), np.uint8))
    with pytest.raises(DataError, match="must be 16-bit") as info:
        FramesDataset(frames_copy)[2]
    assert "frame-000002.depth.png" in str(info.value)


def test_depth_of_wrong_size(frames_copy):
    cv2.imwrite(str(frames_copy / "frame-000000.depth.png"), np.zeros((240, 320), np.uint16))
    with pytest.raises(DataError, match="320x240, expected 640x480"):
        FramesDataset(frames_copy)[0]


def test_pose_file_of_wrong_shape(frames_copy):
    (frames_copy / "frame-000001.pose.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    with pytest.raises(DataError, match="must hold 4x4 numbers, found 12") as info:
        FramesDataset(frames_copy)
    assert "frame-000001.pose.txt" in str(info.value)


def test_pose_file_with_text(frames_copy):
    (frames_copy / "frame-000001.pose.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 zero\n0 0 0 1\n")
    with pytest.raises(DataError, match="not a number"):
        FramesDataset(frames_copy)


def test_missing_colour_frame(frames_copy):
    (frames_copy / "frame-000002.color.jpg").unlink()
    with pytest.raises(DataError, match="colour image not found"):
        FramesDataset(frames_copy)


def test_tsv_without_needed_columns(tmp_path):
    tsv = tmp_path / "labels.tsv"
    tsv.write_text("id\traw_category\tcategory\n1\twall\twall\n")
    with pytest.raises(DataError, match=r"lacks column\(s\) \['nyu40id'\]"):
        read_label_tsv(tsv)


def test_scannet_with_bad_tsv_fails_at_construction(scannet_root, tmp_path):
    bad = tmp_path / "bad.tsv"
    bad.write_text("id\tnyu40id\n1\twall\n")
    with pytest.raises(DataError, match="line 2: id and nyu40id must be whole numbers"):
        ScanNetDataset(scannet_root, label_map=bad)


def test_scannet_missing_scene(scannet_root):
    with pytest.raises(DataError, match="scene folder not found"):
        ScanNetDataset(scannet_root, scenes=["scene9999_00"])


def test_timestamp_file_with_malformed_line(tmp_path):
    path = tmp_path / "rgb.txt"
    path.write_text("# comment\n1.0 rgb/1.png\nabc rgb/2.png\n")
    with pytest.raises(DataError, match="line 3: timestamp 'abc' is not a number"):
        read_stamped_lines(path)
    path.write_text("1.0\n")
    with pytest.raises(DataError, match="line 1: expected a timestamp and 1 more field"):
        read_stamped_lines(path)


def test_tum_sequence_with_malformed_line(tum_root, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(next(tum_root.iterdir()), seq)
    (seq / "depth.txt").write_text((seq / "depth.txt").read_text() + "12x depth/x.png\n")
    with pytest.raises(DataError, match=r"depth.txt: line \d+: timestamp '12x'"):
        TUMDataset(seq)


def test_replica_trajectory_shorter_than_frames(tmp_path):
    src = shared_path("replica_office0_nvblox", "replica")
    scene = tmp_path / "office0"
    shutil.copytree(src / "office0" / "results", scene / "results")
    lines = (src / "office0" / "traj.txt").read_text().splitlines()[:2]
    (scene / "traj.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="frame 2 has no pose: the trajectory has only 2 lines"):
        ReplicaDataset(tmp_path)


@pytest.mark.parametrize("value", [0, -1, 1.5])
def test_every_n_must_be_positive_whole(value):
    with pytest.raises(ConfigError, match="every_n"):
        check_every_n(value)


@pytest.mark.parametrize("value", [[480], [4, 4], [480, 640, 3]])
def test_image_size_must_be_h_w(value):
    with pytest.raises(ConfigError, match="image_size"):
        check_image_size(value)
