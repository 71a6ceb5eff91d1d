"""Data layer: frames/s of the loaders (decode + registration + tensors) against bare OpenCV decoding."""

from __future__ import annotations

import time

import cv2
import numpy as np

from semmap.data.synthetic import SyntheticScenes
from semmap.data.synthetic.generate import COLOUR_CAMERA, DEPTH_CAMERA
from semmap.data.synthetic.layout import sample_room
from semmap.data.synthetic.path import camera_path
from semmap.data.synthetic.render import SceneArrays, cast, shade_hits


def _rate(fn, n: int) -> float:
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - start)


def run() -> dict:
    ds = SyntheticScenes(progress=False)
    n = 60
    loader = _rate(lambda i: ds[i], n)

    def bare(i):
        r = ds.records[i]
        cv2.imread(str(r.files["color"]))
        cv2.imread(str(r.files["depth"]), cv2.IMREAD_UNCHANGED)
        cv2.imread(str(r.files["label"]), cv2.IMREAD_UNCHANGED)

    reference = _rate(bare, n)
    rng = np.random.default_rng(0)
    room = sample_room(rng, "office")
    scene = SceneArrays.from_room(room)
    poses = camera_path(room, 10, rng)

    def render(i):
        cast(scene, DEPTH_CAMERA, poses[i])
        shade_hits(scene, poses[i], *cast(scene, COLOUR_CAMERA, poses[i]))

    render_rate = _rate(render, 10)
    return {
        "scannet_loader_fps": loader,
        "opencv_decode_fps": reference,
        "loader_vs_decode": loader / reference,
        "render_fps": render_rate,
        "summary": [
            f"ScanNet-layout loader: {loader:.1f} frames/s (colour 960x720 registered to 640x480, labels, depth)",
            f"bare OpenCV decode of the same files: {reference:.1f} frames/s (loader at {loader / reference:.2f}x)",
            f"synthetic renderer: {render_rate:.1f} frames/s (depth 640x480 + colour 960x720, {len(room.boxes)} boxes)",
        ],
    }
