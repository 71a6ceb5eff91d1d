"""Bad data files through the real entry point (evaluate.py, in this process): a one-line error that names the
file, exit status 2, no traceback, and, where the file would have given a wrong answer, no result written at all.
Then the checks themselves, one rule each: poses (`se3.rigid_mask`), intrinsics (`Intrinsics.problem`), whole
images (`image_bytes_problem`), text files (`read_text`)."""

import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from semmap.data.base import check_pose, intrinsics_from_matrix, intrinsics_setting, read_pose
from semmap.data.scannet import read_label_tsv
from semmap.errors import ConfigError, DataError
from semmap.formats.trajectory import read_matrix_rows, read_trajectory
from semmap.geometry.se3 import RIGID_TOLERANCE, is_rigid, rigid_mask, rigid_problem
from semmap.tasks.crf_table import read_report
from semmap.types import Intrinsics
from semmap.utils.io import image_bytes_problem, read_label_png, read_rgb, read_text, read_uint16_png

from conftest import shared_path
from helpers import assert_user_error, copy_seven_scenes, run_main

HYDRA_ONLY = {"config.yaml", ".hydra", "evaluate.log"}  # what a run that fails on its data may leave
SCENE = "scene0000_00"
SEVEN = ("7scenes_tsdf_fusion_python", "data")


# -- building bad copies of small real data ------------------------------------------------------------------------

@pytest.fixture
def scannet(tmp_path, scannet_root):
    """A fresh copy of the ScanNet-layout root (4 real frames, the last with an -inf pose, the real TSV)."""
    return shutil.copytree(scannet_root, tmp_path / "scannet")


@pytest.fixture
def frames(tmp_path):
    """Three real 7-Scenes frames with their camera-intrinsics.txt."""
    return copy_seven_scenes(tmp_path / "seq")


def truncate(path, keep=0.6):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def write_matrix(path, M):
    np.savetxt(path, np.asarray(M, dtype=np.float64))
    return path


def sheared(T, k=0.3):
    T = np.array(T, dtype=np.float64)
    T[:3, :3] = T[:3, :3] @ np.array([[1, k, 0], [0, 1, 0], [0, 0, 1]])
    return T


def scaled(T, s=2.0):
    T = np.array(T, dtype=np.float64)
    T[:3, :3] *= s
    return T


def binary(path):
    path.write_bytes(bytes(range(256)) * 8)
    return path


def intrinsics_file(path, change):
    """Rewrite a ScanNet 4x4 (or 3x3) intrinsics file with change(M) applied."""
    M = np.loadtxt(path)
    change(M)
    return write_matrix(path, M)


def set_entries(**entries):
    index = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2), "skew": (0, 1)}

    def change(M):
        for key, value in entries.items():
            M[index[key]] = value
    return change


def evaluate(*args):
    return run_main("evaluate.py", list(args))


def inspect(data, root, out, *extra):
    return evaluate("task=inspect", f"data={data}", f"data.root={root}", "task.sheet_frames=1", f"output_dir={out}",
                    *extra)


def maps(root, out, *extra):
    return evaluate("task=maps", "data=scannet", f"data.root={root}", f"task.scenes=[{SCENE}]",
                    "map.methods=[single_view]", "map.resolutions=[0.08]", "task.figures=false", "task.progress=false",
                    "labels=gt", "poses=gt", f"output_dir={out}", *extra)


def assert_nothing_written(out):
    left = {p.name for p in out.iterdir()} if out.exists() else set()
    assert left <= HYDRA_ONLY, f"a failed run left {sorted(left - HYDRA_ONLY)}"


# -- 1. silent wrong answers: now an error naming the file, and nothing written -----------------------------------

def spoil_scannet(root, case):
    """Spoil one file of the ScanNet copy; returns (the file the error must name, a phrase it must hold)."""
    scene = root / SCENE
    if case == "truncated_jpeg":
        return truncate(scene / "color" / "1.jpg"), "colour image is truncated"
    if case == "truncated_depth_png":
        return truncate(scene / "depth" / "2.png"), "depth image is truncated"
    if case == "truncated_label_png":
        return truncate(scene / "label-filt" / "0.png"), "label image is truncated"
    if case == "sheared_pose":
        path = scene / "pose" / "1.txt"
        return write_matrix(path, sheared(np.loadtxt(path))), "not a rigid transform"
    if case == "scaled_pose":
        path = scene / "pose" / "0.txt"
        return write_matrix(path, scaled(np.loadtxt(path))), "not a rigid transform"
    if case == "pose_partly_nan":
        path = scene / "pose" / "2.txt"
        T = np.loadtxt(path)
        T[0, 3] = np.nan
        return write_matrix(path, T), "not finite"
    if case == "fx_zero":
        return intrinsics_file(scene / "intrinsic" / "intrinsic_depth.txt", set_entries(fx=0)), "fx = 0"
    if case == "intrinsics_all_zero":
        path = scene / "intrinsic" / "intrinsic_color.txt"
        return write_matrix(path, np.zeros((4, 4))), "impossible intrinsics"
    if case == "intrinsics_not_finite":
        return (intrinsics_file(scene / "intrinsic" / "intrinsic_depth.txt", set_entries(fy=np.inf)),
                "fy not finite")
    if case == "principal_point_outside":
        return (intrinsics_file(scene / "intrinsic" / "intrinsic_depth.txt", set_entries(cx=5000)),
                "principal point (5000, ")
    if case == "skewed_camera":
        return (intrinsics_file(scene / "intrinsic" / "intrinsic_color.txt", set_entries(skew=3.0)),
                "not a pinhole camera matrix")
    if case == "every_pose_lost":
        for path in (scene / "pose").glob("*.txt"):
            write_matrix(path, np.full((4, 4), -np.inf))
        return scene / "pose", "every pose of the scene is marked lost"
    raise AssertionError(case)


SILENT_SCANNET = ["truncated_jpeg", "truncated_depth_png", "truncated_label_png", "sheared_pose", "scaled_pose",
                  "pose_partly_nan", "fx_zero", "intrinsics_all_zero", "intrinsics_not_finite",
                  "principal_point_outside", "skewed_camera", "every_pose_lost"]


@pytest.mark.parametrize("case", SILENT_SCANNET)
def test_scannet_file_that_gave_a_wrong_answer_stops_inspect(case, scannet, tmp_path):
    named, phrase = spoil_scannet(scannet, case)
    out = tmp_path / "out"
    assert_user_error(inspect("scannet", scannet, out), str(named), phrase)
    assert_nothing_written(out)


@pytest.mark.parametrize("case", SILENT_SCANNET)
def test_scannet_file_that_gave_a_wrong_answer_stops_maps(case, scannet, tmp_path):
    named, phrase = spoil_scannet(scannet, case)
    out = tmp_path / "out"
    line = assert_user_error(maps(scannet, out), str(named), phrase)
    assert "ground-truth labels" not in line  # the old wrong blame of a scene whose poses are all lost
    assert_nothing_written(out)


def test_scene_of_lost_poses_names_its_files_not_the_labels(scannet, tmp_path):
    spoil_scannet(scannet, "every_pose_lost")
    line = assert_user_error(maps(scannet, tmp_path / "out"), str(scannet / SCENE / "pose"))
    assert "all 4 read (0.txt, 1.txt, 2.txt, ...)" in line


def test_lost_poses_are_frames_without_pose_not_errors(scannet, tmp_path):
    """ScanNet's -inf poses (lost tracking) are skipped and counted, the rest of the scene is used."""
    out = tmp_path / "out"
    result = inspect("scannet", scannet, out)
    assert result.code == 0, result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == 3 and report["skipped"] == {"invalid_pose": 1}


def spoil_frames(root, case):
    if case == "truncated_jpeg":
        return truncate(root / "frame-000001.color.jpg", 0.9), "colour image is truncated"
    if case == "truncated_depth_png":
        return truncate(root / "frame-000002.depth.png", 0.95), "depth image is truncated"
    if case == "scaled_pose":
        path = root / "frame-000001.pose.txt"
        return write_matrix(path, scaled(np.loadtxt(path))), "not a rigid transform"
    if case == "sheared_pose":
        path = root / "frame-000002.pose.txt"
        return write_matrix(path, sheared(np.loadtxt(path), 0.05)), "not a rigid transform"
    if case == "principal_point_outside":
        return intrinsics_file(root / "camera-intrinsics.txt", set_entries(cy=-40)), "principal point (320, -40)"
    if case == "fx_negative":
        return intrinsics_file(root / "camera-intrinsics.txt", set_entries(fx=-585)), "fx = -585"
    if case == "every_pose_lost":
        for path in root.glob("*.pose.txt"):
            write_matrix(path, np.full((4, 4), -np.inf))
        return root, "every pose of the scene is marked lost"
    raise AssertionError(case)


@pytest.mark.parametrize("case", ["truncated_jpeg", "truncated_depth_png", "scaled_pose", "sheared_pose",
                                  "principal_point_outside", "fx_negative", "every_pose_lost"])
def test_seven_scenes_file_that_gave_a_wrong_answer(case, frames, tmp_path):
    named, phrase = spoil_frames(frames, case)
    out = tmp_path / "out"
    assert_user_error(inspect("frames", frames, out), str(named), phrase)
    assert_nothing_written(out)


@pytest.mark.parametrize("value, phrase", [("[585,585,320,900]", "outside the 640x480 image"),  # needs the image
                                           ("[0,585,320,240]", ""), ("[585,585,.nan,240]", ""), ("[1,2]", "")])
def test_impossible_intrinsics_setting_names_the_key(value, phrase, frames, tmp_path):
    """The settings' schema refuses some of these before the loader does; either way the key is named."""
    out = tmp_path / "out"
    assert_user_error(inspect("frames", frames, out, f"data.intrinsics={value}"), "data.intrinsics", phrase)
    assert_nothing_written(out)


def test_tum_intrinsics_setting_checked_against_the_image(tum_root, tmp_path):
    out = tmp_path / "out"
    assert_user_error(inspect("tum", tum_root, out, "data.intrinsics=[525,525,319.5,2000]"), "data.intrinsics",
                      "outside the 640x480 image")
    assert_nothing_written(out)


@pytest.fixture
def replica(tmp_path):
    """The real Replica office0 frames (NICE-SLAM layout) and its camera file."""
    src = shared_path("replica_office0_nvblox", "replica")
    root = tmp_path / "replica"
    shutil.copytree(src / "office0" / "results", root / "office0" / "results")
    shutil.copy(src / "office0" / "traj.txt", root / "office0" / "traj.txt")
    shutil.copy(src / "cam_params.json", root / "cam_params.json")
    return root


def test_replica_sheared_pose_names_the_line(replica, tmp_path):
    traj = replica / "office0" / "traj.txt"
    lines = traj.read_text().splitlines()
    lines[1] = " ".join(f"{v:.9g}" for v in sheared(np.array(lines[1].split(), dtype=float).reshape(4, 4)).ravel())
    traj.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert_user_error(inspect("replica", replica, out), str(traj), "line 2: not a rigid transform")
    assert_nothing_written(out)


def test_replica_camera_file_with_impossible_focal_length(replica, tmp_path):
    path = replica / "cam_params.json"
    camera = json.loads(path.read_text())
    (camera["camera"] if "camera" in camera else camera)["fx"] = 0.0
    path.write_text(json.dumps(camera))
    out = tmp_path / "out"
    assert_user_error(inspect("replica", replica, out), str(path), "impossible intrinsics: fx = 0")
    assert_nothing_written(out)


def test_trajectory_file_with_a_sheared_pose_stops_maps(scannet, tmp_path):
    """poses=file goes through the same rule as the dataset's pose files."""
    poses = [np.loadtxt(scannet / SCENE / "pose" / f"{i}.txt") for i in range(3)]
    poses[1] = sheared(poses[1])
    traj = tmp_path / "traj.txt"
    traj.write_text("\n".join(" ".join(f"{v:.9g}" for v in T.ravel()) for T in poses) + "\n")
    out = tmp_path / "out"
    assert_user_error(maps(scannet, out, "poses=file", f"poses.path={traj}", "poses.format=rows4x4"), str(traj),
                      "line 2: not a rigid transform")
    assert_nothing_written(out)


# -- 2. garbage files: one line, not a traceback -------------------------------------------------------------------

def test_binary_label_tsv(scannet, tmp_path):
    tsv = binary(scannet / "scannetv2-labels.combined.tsv")
    assert_user_error(inspect("scannet", scannet, tmp_path / "a"), str(tsv), "label TSV is not a text file")
    assert_user_error(maps(scannet, tmp_path / "b"), str(tsv), "label TSV is not a text file")


def test_label_tsv_in_another_encoding(scannet, tmp_path):
    tsv = scannet / "scannetv2-labels.combined.tsv"
    tsv.write_bytes(tsv.read_bytes().replace(b"wall", "wäll".encode("latin-1"), 1))
    assert_user_error(inspect("scannet", scannet, tmp_path / "a"), str(tsv), "label TSV is not UTF-8 text")


@pytest.mark.parametrize("name, phrase", [(f"{SCENE}/pose/1.txt", "pose file is not"),
                                          (f"{SCENE}/intrinsic/intrinsic_depth.txt", "depth intrinsics is not"),
                                          (f"{SCENE}/label-filt/1.png", "label image does not decode"),
                                          (f"{SCENE}/color/2.jpg", "colour image does not decode")])
def test_binary_scannet_files(name, phrase, scannet, tmp_path):
    path = binary(scannet / name)
    assert_user_error(inspect("scannet", scannet, tmp_path / "out"), str(path), phrase)


def test_binary_split_file(scannet, tmp_path):
    split = binary(tmp_path / "split.txt")
    assert_user_error(inspect("scannet", scannet, tmp_path / "out", f"data.split_file={split}"), str(split),
                      "scene list is not")


@pytest.mark.parametrize("name, phrase", [("camera-intrinsics.txt", "camera intrinsics is not"),
                                          ("frame-000000.pose.txt", "pose file is not")])
def test_binary_seven_scenes_files(name, phrase, frames, tmp_path):
    path = binary(frames / name)
    assert_user_error(inspect("frames", frames, tmp_path / "out"), str(path), phrase)


def test_binary_tum_list(tum_root, tmp_path):
    seq = shutil.copytree(next(tum_root.iterdir()), tmp_path / "tum" / "rgbd_dataset_freiburg1_xyz")
    path = binary(seq / "rgb.txt")
    assert_user_error(inspect("tum", seq.parent, tmp_path / "out"), str(path), "timestamp list is not")


def test_binary_replica_camera_file(replica, tmp_path):
    path = binary(replica / "cam_params.json")
    assert_user_error(inspect("replica", replica, tmp_path / "out"), str(path), "camera file is not")


def test_binary_trajectory_file(scannet, tmp_path):
    traj = binary(tmp_path / "traj.txt")
    assert_user_error(maps(scannet, tmp_path / "out", "poses=file", f"poses.path={traj}"), str(traj),
                      "trajectory file is not")


GOOD_BLOCK = {"overall_acc": 0.8, "mean_class_acc": 0.6, "miou": 0.5}


@pytest.mark.parametrize("content, phrase", [
    (bytes(range(256)) * 4, "segmentation report is not a text file"),
    (b'{"pre_crf": {', "segmentation report is not valid JSON"),
    (b"[1, 2]", "has no pre_crf / post_crf blocks"),
    (json.dumps({"pre_crf": [], "post_crf": GOOD_BLOCK}).encode(), "pre_crf is not a block"),
    (json.dumps({"pre_crf": GOOD_BLOCK, "post_crf": {"overall_acc": 0.8}}).encode(), "post_crf lacks mean_class_acc"),
    (json.dumps({"pre_crf": GOOD_BLOCK, "post_crf": {**GOOD_BLOCK, "miou": "high"}}).encode(),
     "post_crf.miou must be a fraction"),
])
def test_crf_table_of_a_bad_report(content, phrase, tmp_path):
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"model": "m", "split": "val", "pre_crf": GOOD_BLOCK, "post_crf": GOOD_BLOCK}))
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    out = tmp_path / "out"
    assert_user_error(evaluate("task=crf_table", f"reports=[{good},{bad}]", f"output_dir={out}"), str(bad), phrase)
    assert_nothing_written(out)


def test_crf_table_of_good_reports_with_null_accuracy(tmp_path):
    paths = []
    for split, acc in (("val", 0.8), ("test", None)):
        paths.append(tmp_path / f"{split}.json")
        paths[-1].write_text(json.dumps({"model": "m", "split": split, "pre_crf": {**GOOD_BLOCK, "miou": acc},
                                         "post_crf": GOOD_BLOCK}))
    result = evaluate("task=crf_table", f"reports=[{paths[0]},{paths[1]}]", f"output_dir={tmp_path / 'out'}")
    assert result.code == 0, result.stderr
    table = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [c["pre_crf"]["miou"] for c in table["columns"]] == [0.8, None]


# -- the checks themselves -----------------------------------------------------------------------------------------

def seven_scenes_poses():
    root = shared_path(*SEVEN)
    return np.stack([np.loadtxt(p) for p in sorted(root.glob("*.pose.txt"))])


def test_real_poses_pass_the_rule_and_it_is_needed():
    T = seven_scenes_poses()
    ortho = np.abs(np.einsum("nji,njk->nik", T[:, :3, :3], T[:, :3, :3]) - np.eye(3)).max()
    assert 1e-5 < ortho < RIGID_TOLERANCE / 2  # stored with 7-8 digits: a tighter tolerance would refuse them
    assert bool(rigid_mask(torch.from_numpy(T)).all())


@pytest.mark.parametrize("bad, phrase", [
    (lambda T: scaled(T, 2.0), "max |R^T R - I| = 3"),
    (lambda T: sheared(T, 0.3), "not orthonormal"),
    (lambda T: T @ np.diag([1.0, 1.0, -1.0, 1.0]), "|det R - 1| = 2"),  # a reflection
    (lambda T: np.vstack([T[:3], [[0, 0, 0.5, 1]]]), "the last row is 0 0 0.5 1"),
    (lambda T: np.where(np.eye(4, dtype=bool), np.nan, T), "not finite"),
])
def test_rigid_problem_says_what_is_wrong(bad, phrase):
    T = seven_scenes_poses()[0]
    assert rigid_problem(torch.from_numpy(T)) is None
    problem = rigid_problem(torch.from_numpy(bad(T)))
    assert problem is not None and phrase in problem
    assert not bool(rigid_mask(torch.from_numpy(bad(T))))


@pytest.mark.parametrize("stretch", [2e-4, 4e-4, 6e-4, 2e-3, 1e-2])
def test_one_rule_for_dataset_poses_and_trajectory_files(stretch, tmp_path):
    """A rotation stretched by (1 + stretch) along x: |R^T R - I| ~ 2 * stretch. Pose file, trajectory file and
    is_rigid give the same answer: accepted below the tolerance, refused above."""
    T = scaled(seven_scenes_poses()[0], 1.0)
    T[:3, :3] = T[:3, :3] @ np.diag([1 + stretch, 1.0, 1.0])
    expected = 2 * stretch + stretch**2 <= RIGID_TOLERANCE
    assert is_rigid(torch.from_numpy(T)) == expected
    pose_file = write_matrix(tmp_path / "pose.txt", T)
    traj_file = tmp_path / "traj.txt"
    traj_file.write_text(" ".join(f"{v:.17g}" for v in T.ravel()) + "\n")
    if expected:
        assert np.allclose(read_pose(pose_file), T)
        assert torch.allclose(read_matrix_rows(traj_file).T_wc[0], torch.from_numpy(T))
    else:
        with pytest.raises(DataError, match="not a rigid transform"):
            read_pose(pose_file)
        with pytest.raises(DataError, match="line 1: not a rigid transform"):
            read_trajectory(traj_file)


def test_lost_pose_is_none_and_a_partly_lost_one_an_error(tmp_path):
    assert check_pose(np.full((4, 4), -np.inf), tmp_path / "p.txt") is None
    T = np.full((4, 4), -np.inf)
    T[3] = [0, 0, 0, 1]  # lost, whatever the last row says
    assert check_pose(T, tmp_path / "p.txt") is None
    T = np.eye(4)
    T[2, 3] = np.inf
    with pytest.raises(DataError, match="p.txt: line 4: not a rigid transform: holds values that are not finite"):
        check_pose(T, tmp_path / "p.txt", "line 4: ")
    rows = tmp_path / "traj.txt"
    rows.write_text(" ".join(["-inf"] * 16) + "\n" + " ".join(["nan"] + ["0"] * 15) + "\n")
    with pytest.raises(DataError, match="line 2: not a rigid transform"):
        read_matrix_rows(rows, finite=False)


@pytest.mark.parametrize("K, phrase", [
    (Intrinsics(585, 585, 320, 240, 640, 480), None),
    (Intrinsics(585, 585, 0, 480, 640, 480), None),  # on the border is inside
    (Intrinsics(0, 585, 320, 240, 640, 480), "fx = 0, a focal length must be > 0"),
    (Intrinsics(585, -1, 320, 240, 640, 480), "fy = -1"),
    (Intrinsics(float("nan"), 585, 320, float("inf"), 640, 480), "fx, cy not finite"),
    (Intrinsics(585, 585, 641, 240, 640, 480), "principal point (641, 240) is outside the 640x480 image"),
    (Intrinsics(585, 585, 320, -0.5, 640, 480), "outside"),
    (Intrinsics(20, 585, 320, 240, 640, 480), "field of view over 170 degrees"),
    (Intrinsics(585, 585, 0, 0, 0, 480), "the image is 0x480 pixels"),
])
def test_intrinsics_problem_by_hand(K, phrase):
    problem = K.problem()
    assert problem is None if phrase is None else phrase in problem


def test_intrinsics_checks_name_their_source(tmp_path):
    M = np.array([[585.0, 0, 320], [0, 585, 240], [0, 0, 1]])
    assert intrinsics_from_matrix(M, (480, 640), tmp_path / "K.txt") == Intrinsics(585, 585, 320, 240, 640, 480)
    with pytest.raises(DataError, match=r"K.txt: impossible intrinsics: the principal point \(320, 240\) is outside"):
        intrinsics_from_matrix(M, (200, 200), tmp_path / "K.txt")
    bottom = M.copy()
    bottom[2] = [0, 0, 2]
    with pytest.raises(DataError, match="not a pinhole camera matrix"):
        intrinsics_from_matrix(bottom, (480, 640), tmp_path / "K.txt")
    with pytest.raises(ConfigError, match=r"data.intrinsics: impossible intrinsics: fy = 0"):
        intrinsics_setting([585, 0, 320, 240], (480, 640))
    with pytest.raises(ConfigError, match=r"data.intrinsics must be \[fx, fy, cx, cy\]"):
        intrinsics_setting("abc", (480, 640))


def test_every_cut_of_a_real_jpeg_and_png_is_refused():
    root = shared_path(*SEVEN)
    for path in (root / "frame-000000.color.jpg", root / "frame-000000.depth.png"):
        data = path.read_bytes()
        assert image_bytes_problem(data) is None
        assert image_bytes_problem(data + b"\x00" * 16) is None  # padding after the end is harmless
        for cut in np.linspace(8, len(data) - 1, 60).astype(int):  # shorter: no signature, and does not decode
            assert image_bytes_problem(data[:cut]) is not None, (path.name, cut, len(data))
    assert image_bytes_problem(b"") == "empty (0 bytes)"


def test_truncated_images_decode_silently_without_the_check(tmp_path):
    """The reason for the check: cv2 returns a truncated JPEG as an image (its lower part grey)."""
    root = shared_path(*SEVEN)
    jpg = truncate(shutil.copy(root / "frame-000000.color.jpg", tmp_path / "c.jpg"), 0.6)
    decoded = cv2.imread(str(jpg))
    assert decoded is not None and decoded.shape == (480, 640, 3)
    with pytest.raises(DataError, match=r"c.jpg: colour image is truncated: the JPEG data ends before"):
        read_rgb(jpg)
    png = truncate(shutil.copy(root / "frame-000000.depth.png", tmp_path / "d.png"), 0.999)
    with pytest.raises(DataError, match=r"d.png: depth image is truncated: the PNG data ends before its IEND"):
        read_uint16_png(png, "depth image")
    with pytest.raises(DataError, match=r"d.png: label image is truncated"):
        read_label_png(png)
    np.testing.assert_array_equal(read_rgb(root / "frame-000000.color.jpg"),
                                  cv2.imread(str(root / "frame-000000.color.jpg"))[..., ::-1])


@pytest.mark.parametrize("content, phrase", [
    (bytes(range(256)), "is not a text file (it holds NUL bytes"),
    ("1 0 0".encode("utf-16"), "is not a text file"),
    ("caf\xe9".encode("latin-1"), "is not UTF-8 text (byte 3"),
])
def test_read_text_refuses_what_is_not_utf8_text(content, phrase, tmp_path):
    path = tmp_path / "f.txt"
    path.write_bytes(content)
    with pytest.raises(DataError, match=f"f.txt: list {phrase}".replace("(", r"\(")):
        read_text(path, "list")
    path.write_bytes("\ufeffid\tnyu40id\n1\t1\n".encode("utf-8"))  # a BOM is dropped
    assert read_text(path).startswith("id")
    assert read_label_tsv(path)[1] > 0


def test_unit_readers_of_garbage(tmp_path):
    bad = binary(tmp_path / "bad")
    with pytest.raises(DataError, match="label TSV is not a text file"):
        read_label_tsv(bad)
    with pytest.raises(DataError, match="segmentation report is not a text file"):
        read_report(bad)
    with pytest.raises(DataError, match="trajectory file is not a text file"):
        read_trajectory(bad)
    ids = tmp_path / "ids.tsv"
    ids.write_text("id\tnyu40id\n-3\t1\n")
    with pytest.raises(DataError, match=r"ids must be 0..1000000, found -3..-3"):
        read_label_tsv(ids)
