"""Render procedural rooms into ScanNet's exported layout, once, into a cache folder."""

from __future__ import annotations

import fcntl
import json
import logging
import multiprocessing
import os
import shutil
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm.auto import tqdm

from semmap.data.scannet import TSV_NAME, ScanNetDataset
from semmap.data.synthetic.layout import PATTERN, RAW_CATEGORIES, ROOM_KINDS, sample_room
from semmap.data.synthetic.path import camera_path
from semmap.data.synthetic.render import SceneArrays, cast, incidence_cos, shade_hits
from semmap.data.synthetic.sensor import depth_to_mm, noisy_colour, noisy_depth
from semmap.types import Intrinsics
from semmap.errors import ConfigError, DataError, UnknownScenes
from semmap.utils.io import atomic_path, write_rgb

log = logging.getLogger(__name__)

GENERATOR_VERSION = 3
DEPTH_CAMERA = Intrinsics(577.87, 577.87, 319.5, 239.5, 640, 480)  # ScanNet's depth camera
# A colour camera of its own (other intrinsics, a slightly wider view than depth, as in real scans), at the depth
# camera's size: the loader resamples colour to the depth grid either way, and rendering a larger image doubled
# the time of a fresh machine's first run for pixels no task reads.
COLOUR_CAMERA = Intrinsics(556.0, 556.0, 319.5, 239.5, 640, 480)


def default_cache_dir() -> Path:
    """$SEMMAP_CACHE, else ~/.cache/semmap (an empty $SEMMAP_CACHE counts as unset, not as the working folder)."""
    return Path(os.environ.get("SEMMAP_CACHE") or Path.home() / ".cache" / "semmap")


def _matrix_text(M: np.ndarray) -> str:
    return "\n".join(" ".join(f"{v:.9f}" for v in row) for row in M) + "\n"


def _intrinsic_4x4(K: Intrinsics) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = K.K.numpy()
    return M


def write_tsv(path: Path) -> None:
    """A label TSV with ScanNet's columns for the raw categories the generator uses."""
    header = ["id", "raw_category", "category", "count", "nyu40id", "eigen13id", "nyuClass", "nyu40class"]
    rows = ["\t".join(header)]
    for raw, name, nyu, nyu_name in RAW_CATEGORIES:
        rows.append("\t".join([str(raw), name, name, "1", str(nyu), "0", nyu_name, nyu_name]))
    path.write_text("\n".join(rows) + "\n")


def render_scene(folder: Path, kind: str, num_frames: int, seed: int, step: float, progress: bool) -> None:
    """One room of the given kind rendered along a camera path into folder (ScanNet layout)."""
    rng = np.random.default_rng(seed)
    room = sample_room(rng, kind)
    scene = SceneArrays.from_room(room)
    poses = camera_path(room, num_frames, rng, step)
    generator = torch.Generator().manual_seed(seed)
    for sub in ("color", "depth", "pose", "intrinsic", "label-filt"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    (folder / "intrinsic" / "intrinsic_color.txt").write_text(_matrix_text(_intrinsic_4x4(COLOUR_CAMERA)))
    (folder / "intrinsic" / "intrinsic_depth.txt").write_text(_matrix_text(_intrinsic_4x4(DEPTH_CAMERA)))
    (folder / "intrinsic" / "extrinsic_color.txt").write_text(_matrix_text(np.eye(4)))
    (folder / "intrinsic" / "extrinsic_depth.txt").write_text(_matrix_text(np.eye(4)))
    glass = scene.pattern == PATTERN["glass"]
    for i in tqdm(range(num_frames), desc=f"rendering {folder.name} ({kind})", disable=not progress, leave=False):
        T_wc = poses[i]
        z, surface, axis, rays = cast(scene, DEPTH_CAMERA, T_wc)
        depth = noisy_depth(z, incidence_cos(axis, rays), glass[surface], generator)
        cv2.imwrite(str(folder / "depth" / f"{i}.png"), depth_to_mm(depth))
        z_c, surface_c, axis_c, rays_c = cast(scene, COLOUR_CAMERA, T_wc)
        rgb = shade_hits(scene, T_wc, z_c, surface_c, axis_c, rays_c)
        write_rgb(folder / "color" / f"{i}.jpg", noisy_colour(rgb, generator), jpeg_quality=92)
        cv2.imwrite(str(folder / "label-filt" / f"{i}.png"), scene.raw[surface_c].numpy().astype(np.uint16))
        (folder / "pose" / f"{i}.txt").write_text(_matrix_text(T_wc.numpy()))
    (folder / "room.json").write_text(json.dumps({"kind": kind, "size_m": room.size.tolist(),
                                                  "boxes": len(room.boxes), "seed": seed}, indent=1))


def scene_names(num_scenes: int) -> list[str]:
    return [f"scene{k:04d}_00" for k in range(num_scenes)]


def generate_scenes(root: str | Path | None = None, num_scenes: int = 25, frames_per_scene: int = 36, seed: int = 0,
                    step: float = 0.03, progress: bool = True, only: list[str] | None = None) -> Path:
    """Render whichever of the scenes are not cached yet; returns the folder holding them (and the TSV).

    Scenes are cached one by one, so asking for more scenes later renders only the new ones. `only`: names among
    the num_scenes to render (the rest are left for a later call); a scene is the same whichever set it came with.
    """
    base = Path(root) if root is not None else default_cache_dir() / "synthetic"
    folder = base / f"v{GENERATOR_VERSION}-seed{seed}-frames{frames_per_scene}-step{step:g}"
    names = scene_names(num_scenes)
    wanted = set(names if only is None else only)
    if not wanted <= set(names):
        raise ValueError(f"scenes {sorted(wanted - set(names))} are not among the {num_scenes} synthetic scenes")
    if (folder / TSV_NAME).is_file() and all((folder / n / "COMPLETE").is_file() for n in wanted):
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a+") as lock:  # "a+": opening must not wipe the holder's pid
        hold_render_lock(lock, folder)  # one process renders; the others wait here, then find it done
        kinds = list(ROOM_KINDS)
        order = np.random.default_rng(seed).permutation(len(kinds))
        todo = [k for k, n in enumerate(names) if n in wanted and not (folder / n / "COMPLETE").is_file()]
        if todo:
            log.info("rendering %d synthetic scene(s) into %s", len(todo), folder)
        jobs = [(folder, names[k], kinds[order[k % len(kinds)]], frames_per_scene, seed * 1000 + k, step)
                for k in todo]
        workers = min(len(jobs), os.cpu_count() or 1)
        if workers <= 1:
            for job in tqdm(jobs, desc="synthetic scenes", disable=not progress or not jobs):
                _render_one(*job, progress)
        else:  # one scene per process (rendering is single-threaded); the result is the same as one by one
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=context, initializer=_one_thread) as pool:
                futures = [pool.submit(_render_one, *job, False) for job in jobs]
                for future in tqdm(as_completed(futures), total=len(futures), desc=f"synthetic scenes ({workers} "
                                   f"processes)", disable=not progress):
                    future.result()
        if not (folder / TSV_NAME).is_file():
            with atomic_path(folder / TSV_NAME) as tmp:
                write_tsv(tmp)
    return folder


def hold_render_lock(lock, folder: Path) -> None:
    """Take the folder's render lock, waiting while another process renders; the holder writes its pid in.

    A process started by multiprocessing's spawn re-imports the parent's main script; a script that builds the
    synthetic scenes outside `if __name__ == "__main__":` would then wait here for its own parent, which waits
    for it: that is refused with a message instead of hanging."""
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        holder = lock.read().strip()
        importing_main = getattr(multiprocessing.current_process(), "_inheriting", False)  # as spawn's own check
        if importing_main and holder == str(os.getppid()):
            raise DataError(folder, "the synthetic scenes are being rendered by this process's parent, which "
                            "waits for this process: a script that starts processes (the renderer does) must keep "
                            "its code under `if __name__ == \"__main__\":`") from None
        log.info("waiting for process %s, which is rendering into %s", holder or "(unknown)", folder)
        fcntl.flock(lock, fcntl.LOCK_EX)
    lock.seek(0)
    lock.truncate()
    lock.write(str(os.getpid()))
    lock.flush()


def _one_thread() -> None:
    torch.set_num_threads(1)


def _render_one(folder: Path, name: str, kind: str, frames: int, seed: int, step: float, progress: bool) -> None:
    """Render one scene into a hidden partial folder, then move it into place (an interrupted run leaves none)."""
    for stale in folder.glob(f".{name}.partial-*"):  # left by an interrupted run; we hold the lock
        shutil.rmtree(stale, ignore_errors=True)
    tmp = folder / f".{name}.partial-{os.getpid()}"
    render_scene(tmp, kind, frames, seed, step, progress)
    (tmp / "COMPLETE").write_text(json.dumps({"version": GENERATOR_VERSION, "kind": kind, "seed": seed,
                                              "frames": frames, "step": step}) + "\n")
    shutil.rmtree(folder / name, ignore_errors=True)
    os.replace(tmp, folder / name)


def SyntheticScenes(root=None, num_scenes: int = 25, frames_per_scene: int = 36, seed: int = 0, step: float = 0.03,
                    scenes=None, every_n: int = 1, image_size=None, progress: bool = True,
                    classes: str = "scannet20") -> ScanNetDataset:
    """The synthetic scenes (rendered on first use) read back through the ScanNet loader, labelled in `classes`
    (scannet20, or nyu40: the NYU ids of the same 20 classes, as ScanNet's TSV gives them)."""
    names = scene_names(num_scenes)
    if scenes is not None:
        scenes = [scenes] if isinstance(scenes, str) else list(scenes)
        unknown = [s for s in scenes if s not in names]
        if unknown:
            raise UnknownScenes(unknown, f"the {num_scenes} synthetic scenes ({names[0]} .. {names[-1]})")
    folder = generate_scenes(root, num_scenes, frames_per_scene, seed, step, progress, only=scenes)  # the picked only
    dataset = ScanNetDataset(folder, scenes=scenes or names, every_n=every_n, image_size=image_size,
                             label_map=folder / TSV_NAME, classes=classes)
    dataset.name = "synthetic"
    return dataset
