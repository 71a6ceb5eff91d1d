"""Helpers shared by several test modules: composing the shipped configs, running the entry points, checking
depth reprojection, and a tiny map of the map protocol written here (it joins task=maps by config alone)."""

from __future__ import annotations

import contextlib
import io
import os
import runpy
import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from conftest import REPO
from semmap.geometry.projection import project_points, transform_points, unproject_depth
from semmap.geometry.se3 import invert
from semmap.mapping.protocol import MapElements, Rendering
from semmap.observation import Observation
from semmap.tasks.search import register_resolvers

CONFIGS = str(REPO / "configs")


def compose_cfg(config: str, overrides: list[str], output_dir: Path):
    register_resolvers()
    with initialize_config_dir(CONFIGS, version_base="1.3"):
        cfg = compose(config, overrides=[*overrides, f"output_dir={output_dir}"])
    OmegaConf.resolve(cfg)
    return cfg


def run_cli(script: str, args: list[str], timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, str(REPO / script), *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout)


def reprojection_residual(src, dst) -> np.ndarray:
    """|depth difference| (m) of src's points seen in dst where both have depth."""
    points_c = unproject_depth(src.depth[0].double(), src.K).reshape(-1, 3)
    points_c = points_c[points_c[:, 2] > 0]
    points_w = transform_points(src.T_wc, points_c)
    in_dst = transform_points(invert(dst.T_wc), points_w)
    uv, z = project_points(in_dst, dst.K)
    u, v = uv[:, 0].round().long(), uv[:, 1].round().long()
    ok = (z > 0) & (u >= 0) & (u < dst.width) & (v >= 0) & (v < dst.height)
    measured = dst.depth[0].double()[v[ok], u[ok]]
    has = measured > 0
    return (measured[has] - z[ok][has]).abs().numpy()


class MajorityMap:
    """A map without elements: it remembers the most frequent predicted class and shows it at every pixel."""

    name = "majority"

    def __init__(self, num_classes: int = 21):
        self.votes = torch.zeros(num_classes, dtype=torch.int64)

    def integrate(self, obs: Observation) -> None:
        labels = obs.probs[1:].argmax(dim=0) + 1
        self.votes += torch.bincount(labels[obs.labelled], minlength=self.votes.numel())

    def render(self, K, T_wc, height, width, probabilities=True) -> Rendering:
        winner = int(self.votes[1:].argmax()) + 1
        return Rendering(torch.full((height, width), winner, dtype=torch.int64))

    def elements(self) -> MapElements:
        empty = torch.empty(0, 3)
        return MapElements(empty, torch.empty(0, dtype=torch.int64), torch.empty(0), empty)

    def nbytes(self) -> int:
        return self.votes.numel() * self.votes.element_size()

    def export(self, folder: Path, name: str) -> list[Path]:
        path = Path(folder) / f"{name}.txt"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(" ".join(str(v) for v in self.votes.tolist()) + "\n")
        return [path]


class Frames:
    """Some frames of a dataset, with their records (for the file named in errors); the frame at position
    `corrupt` gets a NaN depth at `pixel` (row, column)."""

    def __init__(self, dataset, indices, corrupt=None, pixel=(3, 3)):
        self.dataset, self.indices, self.corrupt, self.pixel = dataset, list(indices), corrupt, pixel
        self.records = [dataset.records[i] for i in self.indices]

    def __len__(self):
        return len(self.indices)

    def __getitem__(self, i):
        frame = self.dataset[self.indices[i]]
        if i == self.corrupt:
            depth = frame.depth.clone()
            depth[0, self.pixel[0], self.pixel[1]] = float("nan")
            frame = frame.with_(depth=depth)
        return frame


@dataclass
class EntryResult:
    """What an entry point did: its exit status (0 when it returned), stdout and stderr."""

    code: int
    stdout: str
    stderr: str


def run_main(script: str, args: list[str]) -> EntryResult:
    """Run train.py or evaluate.py in this process, as `python SCRIPT ARGS` would (its __main__ block), with
    stdout and stderr captured. An exception that escapes is a traceback (status 1), as Python would print it."""
    argv, out, err = sys.argv, io.StringIO(), io.StringIO()
    sys.argv = [str(REPO / script), *args]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                runpy.run_path(str(REPO / script), run_name="__main__")
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            except Exception:  # noqa: BLE001 - what the user would see
                traceback.print_exc()
                code = 1
    finally:
        sys.argv = argv
    return EntryResult(code, out.getvalue(), err.getvalue())


def assert_user_error(result: EntryResult, *needles: str) -> str:
    """Exit status 2, one line on stderr ("error: ..."), no traceback, and every needle in that line."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.code == 2, f"exit {result.code}: {result.stderr[-2000:]}"
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr[-2000:]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def copy_seven_scenes(dst: Path, frames: int = 3) -> Path:
    """The first real 7-Scenes frames (colour, depth, pose) and camera-intrinsics.txt copied into dst, to spoil."""
    import shutil

    from conftest import shared_path

    src = shared_path("7scenes_tsdf_fusion_python", "data")
    dst.mkdir(parents=True)
    for i in range(frames):
        for suffix in ("color.jpg", "depth.png", "pose.txt"):
            shutil.copy(src / f"frame-{i:06d}.{suffix}", dst / f"frame-{i:06d}.{suffix}")
    shutil.copy(src / "camera-intrinsics.txt", dst)
    return dst


def write_ade20k(root, sizes):
    """An ADEChallengeData2016-layout fixture: blocks of a few classes, each in its own colour, images of the given
    sizes; class 0 (other) along the border."""
    from semmap.class_sets import ADE20K

    rng = np.random.default_rng(0)
    classes = [1, 4, 8, 20, 150]  # wall, floor, bed, chair, flag
    for split, n in (("training", 6), ("validation", 2)):
        (root / "images" / split).mkdir(parents=True)
        (root / "annotations" / split).mkdir(parents=True)
        for k in range(n):
            h, w = sizes[k % len(sizes)]
            label = np.zeros((h, w), np.uint8)
            for j, c in enumerate(rng.permutation(classes)):
                label[2:-2, 2 + j * (w - 4) // 5: 2 + (j + 1) * (w - 4) // 5] = c
            rgb = ADE20K.palette[label].astype(np.int16) + rng.integers(-8, 8, (h, w, 3))
            cv2.imwrite(str(root / "images" / split / f"ADE_{split}_{k:08d}.jpg"),
                        np.clip(rgb, 0, 255).astype(np.uint8)[:, :, ::-1])
            cv2.imwrite(str(root / "annotations" / split / f"ADE_{split}_{k:08d}.png"), label)
