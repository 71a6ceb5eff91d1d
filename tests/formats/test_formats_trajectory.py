import logging

import numpy as np
import pytest
import torch

from semmap.errors import DataError
from semmap.formats.trajectory import (detect_format, nearest_indices, read_kitti, read_matrix_rows,
                                       read_redwood_log, read_trajectory, read_tum, write_kitti, write_matrix_rows,
                                       write_redwood_log, write_tum)
from semmap.geometry.se3 import make_transform, quat_to_matrix
from semmap.types import Trajectory

from conftest import shared_path


def random_trajectory(n: int = 40, seed: int = 0, fps: float = 30.0) -> Trajectory:
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64)
    t = torch.randn(n, 3, generator=g, dtype=torch.float64) * 2.0
    return Trajectory(1305031102.175304 + torch.arange(n, dtype=torch.float64) / fps,
                      make_transform(quat_to_matrix(q / q.norm(dim=-1, keepdim=True)), t))


def test_tum_round_trip(tmp_path):
    traj = random_trajectory()
    back = read_tum(write_tum(tmp_path / "t.txt", traj))
    assert torch.allclose(back.timestamps, traj.timestamps, atol=1e-6)
    assert torch.allclose(back.T_wc, traj.T_wc, atol=1e-8)


def test_matrix_rows_round_trip_is_exact(tmp_path):
    traj = random_trajectory(fps=30.0)
    back = read_matrix_rows(write_matrix_rows(tmp_path / "traj.txt", traj), fps=30.0)
    assert torch.equal(back.T_wc, traj.T_wc)
    assert torch.allclose(back.timestamps, torch.arange(len(traj), dtype=torch.float64) / 30.0)


def test_kitti_round_trip_is_exact(tmp_path):
    traj = random_trajectory()
    back = read_kitti(write_kitti(tmp_path / "poses.txt", traj), fps=10.0)
    assert torch.equal(back.T_wc, traj.T_wc)
    assert back.timestamps[3] == pytest.approx(0.3)


def test_redwood_round_trip(tmp_path):
    traj = random_trajectory(5)
    ids, back = read_redwood_log(write_redwood_log(tmp_path / "trajectory.log", [0, 2, 4, 6, 8], traj))
    assert ids == [0, 2, 4, 6, 8]
    assert torch.equal(back.T_wc, traj.T_wc)


def test_detect_format_and_read_any(tmp_path):
    traj = random_trajectory(6)
    files = {"tum": write_tum(tmp_path / "a.txt", traj), "rows4x4": write_matrix_rows(tmp_path / "b.txt", traj),
             "kitti": write_kitti(tmp_path / "c.txt", traj),
             "redwood": write_redwood_log(tmp_path / "d.log", list(range(6)), traj)}
    for name, path in files.items():
        assert detect_format(path) == name
        assert torch.allclose(read_trajectory(path).T_wc, traj.T_wc, atol=1e-8)


def test_reads_real_tum_files_with_comments():
    path = shared_path("evo_tum_trajectories", "test", "data", "freiburg1_xyz-groundtruth.txt")
    traj = read_tum(path)
    assert len(traj) == 3000  # 3003 lines, 3 comments
    first = path.read_text().splitlines()[3].split()
    assert traj.timestamps[0].item() == pytest.approx(float(first[0]))
    assert traj.positions[0].tolist() == pytest.approx([float(v) for v in first[1:4]])


def test_reads_real_replica_matrix_rows():
    path = shared_path("replica_office0_nvblox", "replica", "office0", "traj.txt")
    traj = read_matrix_rows(path)
    assert len(traj) == 2000
    assert traj.T_wc[0, 0, 0].item() == pytest.approx(9.062491181555123454e-01)


def test_repeated_stamp_in_real_ground_truth_is_kept_with_a_warning(caplog):
    path = shared_path("evo_tum_trajectories", "test", "data", "fr2_desk_groundtruth.txt")
    with caplog.at_level(logging.WARNING):
        traj = read_tum(path)
    assert len(traj) == 20957
    assert "line 10863" in caplog.text


@pytest.mark.parametrize("line, problem", [
    ("1.0 0 0 0 0 0 0", "line 2: expected 8 numbers, found 7"),
    ("1.0 0 0 zero 0 0 0 1", "line 2: holds text that is not a number"),
    ("1.0 0 0 nan 0 0 0 1", "line 2: holds a value that is not finite"),
    ("1.0 0 0 0 0 0 0 2", "line 2: quaternion has norm 2.0000"),
    ("0.5 0 0 0 0 0 0 1", "line 2: timestamp 0.500000 is earlier than the previous"),
])
def test_bad_tum_lines_are_refused_with_their_line_number(tmp_path, line, problem):
    path = tmp_path / "bad.txt"
    path.write_text("0.9 0 0 0 0 0 0 1\n" + line + "\n")
    with pytest.raises(DataError, match=problem) as error:
        read_tum(path)
    assert str(path) in str(error.value)


def test_nearly_unit_quaternion_is_normalised_with_a_warning(tmp_path, caplog):
    path = tmp_path / "t.txt"
    path.write_text("0 1 2 3 0 0 0 1.005\n")
    with caplog.at_level(logging.WARNING):
        traj = read_tum(path)
    assert "normalised" in caplog.text
    assert torch.allclose(traj.T_wc[0, :3, :3], torch.eye(3, dtype=torch.float64))


def test_non_rigid_matrix_rows_are_refused(tmp_path):
    path = tmp_path / "traj.txt"
    rows = np.tile(np.eye(4).reshape(1, 16), (3, 1))
    rows[2, 0] = 2.0  # scale in the rotation
    np.savetxt(path, rows)
    with pytest.raises(DataError, match="line 3: not a rigid transform"):
        read_matrix_rows(path)


def test_unknown_layout_is_refused(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("1 2 3 4 5\n")
    with pytest.raises(DataError, match="5 fields fit no trajectory format"):
        read_trajectory(path)


def test_empty_and_missing_files(tmp_path):
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(DataError, match="holds no poses"):
        read_tum(tmp_path / "empty.txt")
    with pytest.raises(DataError, match="not found"):
        read_tum(tmp_path / "missing.txt")


def test_nearest_indices_matches_evo():
    from evo.core.sync import matching_time_indices

    rng = np.random.default_rng(1)
    stamps = np.cumsum(rng.uniform(0.005, 0.04, 300))
    query = np.sort(rng.uniform(-0.1, stamps[-1] + 0.1, 200))
    query[:5] = stamps[10:15] + 0.005  # exact ties between two neighbours are possible
    query.sort()
    ours = nearest_indices(query, stamps, 0.01)
    i1, i2 = matching_time_indices(query, stamps, 0.01)
    assert np.nonzero(ours >= 0)[0].tolist() == i1
    assert ours[ours >= 0].tolist() == i2
