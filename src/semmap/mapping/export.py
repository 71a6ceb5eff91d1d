"""Map files: coloured PLY (class colours and RGB), OctoMap .bt and semantic ColorOcTree .ot through pyoctomap, our
semantic .npz.

Every file is written to a temporary name beside the target and renamed when complete.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semmap.classes import PALETTE
from semmap.errors import DataError
from semmap.mapping.fusion import BayesFusion, MaxFusion
from semmap.mapping.occupancy import OccupancyModel
from semmap.mapping.voxel_map import VoxelMap
from semmap.utils.io import atomic_path

NPZ_FORMAT = "semmap-voxel-map"
NPZ_VERSION = 2  # 2: sem_codes (keys of the labelled voxels) replace version 1's sem_index / sem_voxel
NPZ_READS = (1, 2)


def write_ply(path: str | Path, centres: Tensor, label: Tensor, colour: Tensor, confidence: Tensor | None = None,
              palette: np.ndarray = PALETTE) -> Path:
    """Binary PLY of points: x y z, red green blue (class colours), label, confidence, rgb_red rgb_green rgb_blue.

    centres (N,3) metres, label (N,) class ids, colour (N,3) RGB in [0,1], confidence (N,).
    """
    from plyfile import PlyData, PlyElement

    n = int(centres.shape[0])
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
              ("label", "u1"), ("confidence", "f4"), ("rgb_red", "u1"), ("rgb_green", "u1"), ("rgb_blue", "u1")]
    data = np.empty(n, dtype=fields)
    xyz = centres.detach().cpu().to(torch.float32).numpy()
    data["x"], data["y"], data["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    lab = label.detach().cpu().numpy().astype(np.int64)
    cls = palette[lab]
    data["red"], data["green"], data["blue"] = cls[:, 0], cls[:, 1], cls[:, 2]
    data["label"] = lab.astype(np.uint8)
    data["confidence"] = (np.ones(n, np.float32) if confidence is None
                          else confidence.detach().cpu().to(torch.float32).numpy())
    rgb = np.clip(colour.detach().cpu().to(torch.float32).numpy() * 255 + 0.5, 0, 255).astype(np.uint8)
    data["rgb_red"], data["rgb_green"], data["rgb_blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(data, "vertex")], text=False).write(str(tmp))
    return Path(path)


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    from plyfile import PlyData

    vertex = PlyData.read(str(path))["vertex"]
    return {name: np.asarray(vertex[name]) for name in vertex.data.dtype.names}


def with_sensor_model(tree, occ: OccupancyModel):
    """The tree with the map's hit / miss probabilities, clamping and occupancy threshold."""
    tree.setProbHit(occ.prob_hit)
    tree.setProbMiss(occ.prob_miss)
    tree.setClampingThresMin(occ.clamp_min)
    tree.setClampingThresMax(occ.clamp_max)
    tree.setOccupancyThres(occ.occupancy_threshold)
    return tree


def to_octomap(vm: VoxelMap):
    """A pyoctomap OcTree holding each voxel of the map at its log-odds (same resolution and sensor model)."""
    import pyoctomap

    tree = with_sensor_model(pyoctomap.OcTree(vm.resolution), vm.occupancy)
    centres = vm.centres().numpy()
    values = vm.logodds.numpy()
    for value in np.unique(values):  # one call per distinct log-odds value (few: hits and misses are quantised)
        tree.updateNodes(centres[values == value], float(value), lazy_eval=True)
    tree.updateInnerOccupancy()
    return tree


def write_tree(path: str | Path, write, suffix: str) -> Path:
    """A pyoctomap tree's writer (tree.writeBinary for .bt, tree.write for .ot) onto path, atomically."""
    with atomic_path(path) as tmp:
        if not write(str(tmp)):
            raise DataError(path, f"pyoctomap could not write the {suffix} file")
    return Path(path)


def write_bt(path: str | Path, vm: VoxelMap) -> Path:
    """The occupancy as an OctoMap binary tree (.bt: free / occupied per leaf, pruned), written by pyoctomap."""
    return write_tree(path, to_octomap(vm).writeBinary, ".bt")


def to_color_octomap(vm: VoxelMap, palette: np.ndarray = PALETTE):
    """A pyoctomap ColorOcTree of every known voxel at its log-odds, each occupied labelled voxel in its class colour
    (octovis shows it as a semantic map); occupied voxels without a label keep OctoMap's default white."""
    import pyoctomap

    tree = with_sensor_model(pyoctomap.ColorOcTree(vm.resolution), vm.occupancy)
    for centre, value in zip(vm.centres().numpy(), vm.logodds.tolist()):
        tree.updateNode(centre, float(value), lazy_eval=True)
    e = vm.elements()
    for centre, rgb in zip(e.positions.numpy(), palette[e.labels.numpy()].tolist()):
        tree.setNodeColor(centre, *rgb)
    tree.updateInnerOccupancy()
    return tree


def write_ot(path: str | Path, vm: VoxelMap, palette: np.ndarray = PALETTE) -> Path:
    """The semantic map as an OctoMap ColorOcTree file (.ot, full log-odds and a class colour per occupied voxel)."""
    return write_tree(path, to_color_octomap(vm, palette).write, ".ot")


def read_ot(path: str | Path):
    """A pyoctomap ColorOcTree read from an .ot file (DataError when pyoctomap cannot read it)."""
    import pyoctomap

    path = Path(path)
    if not path.is_file():
        raise DataError(path, ".ot file not found")
    with open(path, "rb") as fh:
        if not fh.readline().startswith(b"# Octomap OcTree file"):
            raise DataError(path, "not an OctoMap .ot file (its first line is not '# Octomap OcTree file')")
    tree = pyoctomap.ColorOcTree(0.1).read(str(path))
    if tree is None or not isinstance(tree, pyoctomap.ColorOcTree):
        raise DataError(path, "pyoctomap cannot read this as a ColorOcTree (.ot)")
    return tree


def octomap_leaves(tree) -> tuple[np.ndarray, np.ndarray]:
    """Finest-level voxel keys (M,3) of a pyoctomap tree (pruned leaves expanded) and their occupancy (M,) bool,
    the leaves grouped by depth, so each depth's expansion is one array operation."""
    res = tree.getResolution()
    centres, depths, flags = [], [], []
    for leaf in tree.begin_leafs():
        centres.append(leaf.getCoordinate())
        depths.append(leaf.getDepth())
        flags.append(bool(tree.isNodeOccupied(leaf)))
    if not centres:
        return np.empty((0, 3), np.int64), np.empty(0, bool)
    centres, depths, flags = np.asarray(centres, np.float64).reshape(-1, 3), np.asarray(depths), np.asarray(flags)
    keys, occupied = [], []
    for depth in np.unique(depths):
        at = depths == depth
        n = 1 << (16 - int(depth))  # a leaf at this depth covers n^3 finest voxels
        first = np.round(centres[at] / res - n / 2).astype(np.int64) + 32768
        grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        keys.append((first[:, None, :] + grid[None]).reshape(-1, 3))
        occupied.append(np.repeat(flags[at], n ** 3))
    return np.concatenate(keys), np.concatenate(occupied)


def read_bt(path: str | Path):
    """A pyoctomap OcTree read from a .bt file (DataError when pyoctomap cannot read it)."""
    import pyoctomap

    path = Path(path)
    if not path.is_file():
        raise DataError(path, ".bt file not found")
    tree = pyoctomap.OcTree(0.1)
    if not tree.readBinary(str(path)):
        raise DataError(path, "pyoctomap cannot read this as an OctoMap binary tree (.bt)")
    return tree


def save_npz(path: str | Path, vm: VoxelMap) -> Path:
    """Our semantic map file: voxel keys, log-odds, semantic slots and fused label state, colours, parameters."""
    occ = vm.occupancy
    meta = {"format": NPZ_FORMAT, "version": NPZ_VERSION, "resolution": vm.resolution, "max_range": vm.max_range,
            "scans": vm.scans, "fusion": vm.fusion.name, "num_classes": vm.fusion.num_classes,
            "occupancy": {"prob_hit": occ.prob_hit, "prob_miss": occ.prob_miss, "clamp_min": occ.clamp_min,
                          "clamp_max": occ.clamp_max, "occupancy_threshold": occ.occupancy_threshold}}
    if isinstance(vm.fusion, BayesFusion):
        meta["floor"] = float(np.exp(vm.fusion.log_floor))
        meta["dtype"], meta["top_k"] = vm.fusion.dtype, vm.fusion.top_k
    if isinstance(vm.fusion, MaxFusion):
        meta["decay"] = vm.fusion.decay
    meta["block_bits"] = vm.blocks.bits
    arrays = {"blocks": vm.blocks.table.codes, "codes": vm.codes, "logodds": vm.logodds,
              "sem_codes": vm.blocks.codes(vm.sem_voxel), "colour": vm.colour, "hits": vm.hits, **{f"state_{k}": v for k, v in vm.sem_state.items()}}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)),
                                **{k: v.detach().cpu().numpy() for k, v in arrays.items()})
    return Path(path)


def load_npz(path: str | Path, device=None) -> VoxelMap:
    """A VoxelMap read back from save_npz's file, identical to the one saved."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "semantic map file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: torch.from_numpy(data[k].copy()).to(device or "cpu") for k in data.files if k != "meta"}
    except (ValueError, OSError, KeyError, json.JSONDecodeError, zipfile.BadZipFile) as error:
        raise DataError(path, f"cannot be read as a semantic map (.npz) ({error})") from None
    if meta.get("format") != NPZ_FORMAT:
        raise DataError(path, f"is not a {NPZ_FORMAT} file")
    if meta.get("version") not in NPZ_READS:
        raise DataError(path, f"has format version {meta.get('version')}, this reader knows {list(NPZ_READS)}")
    fusion = (BayesFusion(meta["num_classes"], meta["floor"], meta.get("dtype", "float32"), meta.get("top_k"))
              if meta["fusion"] == "bayes"
              else MaxFusion(meta["num_classes"], meta["decay"]))
    vm = VoxelMap(meta["resolution"], fusion, OccupancyModel(**meta["occupancy"]), meta["max_range"], device,
                  capacity=16, block_bits=meta.get("block_bits", 2))
    codes = arrays["codes"]
    sem_codes = arrays["sem_codes"] if "sem_codes" in arrays else codes[arrays["sem_voxel"].long()]  # version 1
    if "blocks" in arrays:  # the saved block order, so that cells come back in the same order
        vm.blocks.restore(arrays["blocks"])
    cells = vm._voxels(codes)
    vm.cell_logodds[cells] = arrays["logodds"].to(torch.float32)
    vm.known = int(codes.numel())
    sem_cells = vm.blocks.index(sem_codes)
    if bool((sem_cells < 0).any()) or bool(vm.cell_logodds[sem_cells].isnan().any()):
        raise DataError(path, "has labelled voxels that are not among its known voxels")
    vm.sem_voxel = sem_cells.to(torch.int32)
    vm.cell_sem[sem_cells] = torch.arange(sem_cells.numel(), dtype=torch.int32, device=vm.device)
    vm.colour, vm.hits, vm.scans = arrays["colour"], arrays["hits"], int(meta["scans"])
    vm.sem_state = {k[len("state_"):]: v for k, v in arrays.items() if k.startswith("state_")}
    return vm


