"""A sparse semantic occupancy map: OctoMap's log-odds occupancy per voxel, labels fused per occupied voxel."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from semmap.errors import ConfigError, SemmapError
from semmap.geometry.ray_traversal import warm_up
from semmap.geometry.scan import OutsideTreeError, ScanKeys, scan_keys
from semmap.geometry.voxel_keys import keys_to_coords, unpack_keys
from semmap.mapping.fusion import BayesFusion, MaxFusion
from semmap.mapping.occupancy import OccupancyModel
from semmap.mapping.octree import prune
from semmap.classes import PALETTE
from semmap.mapping.protocol import MapElements, Rendering, render_elements
from semmap.observation import Observation
from semmap.mapping.voxel_blocks import VoxelBlocks


class VoxelMap:
    """Voxels in blocks of B^3 cells (VoxelBlocks, OctoMap keys); per-cell and per-labelled-voxel arrays behind them.

    Every voxel a ray passes or ends in is known and has a log-odds occupancy (float32, as OctoMap's; cells of an
    allocated block that no ray touched hold NaN). Voxels that received at least one labelled end point also have a
    semantic slot into the fusion's state and the mean colour of the points that hit them; free voxels have none.
    `insert_scan` is one scan, updated as OctoMap's insertPointCloud; `integrate` takes an observation's scan
    (shared with the other maps of its resolution). Queries (`logodds`, `codes`, `keys()`, `occupied_mask()`)
    list the known voxels in cell order; `semantic_occupied` and `sem_voxel` hold cell indices.

    coherence: None casts every ray whole (OctoMap's voxels exactly) or a CoherentRays; write_octomap: export
    also writes the occupancy as an OctoMap .bt file and the semantic map as a ColorOcTree .ot file;
    block_bits: blocks of 2**block_bits voxels per axis (2: 4^3, the most compact here at 0.02-0.05 m).
    """

    palette = PALETTE  # (K,3) uint8 class colours of its exports (task=maps sets the data's class set's)

    def __init__(self, resolution: float, fusion: BayesFusion | MaxFusion, occupancy: OccupancyModel | None = None,
                 max_range: float = -1.0, device=None, capacity: int = 1 << 10, coherence=None,
                 write_octomap: bool = False, block_bits: int = 2):
        if not resolution > 0:
            raise ConfigError(f"map resolution must be positive, got {resolution}")
        self.resolution = float(resolution)
        self.fusion = fusion
        self.occupancy = occupancy or OccupancyModel()
        self.max_range = float(max_range)
        self.coherence = coherence
        self.write_octomap = bool(write_octomap)
        self._elements: MapElements | None = None
        self._known_cells: Tensor | None = None
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        if self.device.type == "cpu":
            warm_up()  # the compiled ray loop, before any timed insertion
        self.blocks = VoxelBlocks(block_bits, self.device, capacity)
        self.cell_logodds = torch.empty(0, dtype=torch.float32, device=self.device)  # (cells,) NaN: unknown
        self.cell_sem = torch.empty(0, dtype=torch.int32, device=self.device)  # (cells,) semantic slot or -1
        self.known = 0
        self.sem_voxel = torch.empty(0, dtype=torch.int32, device=self.device)  # semantic slot -> cell index
        self.sem_state = fusion.init(0, self.device)
        self.colour = torch.empty(0, 3, dtype=torch.float32, device=self.device)
        self.hits = torch.empty(0, dtype=torch.int32, device=self.device)
        self.scans = 0

    # -- sizes -------------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        """Known voxels."""
        return self.known

    @property
    def num_semantic(self) -> int:
        return int(self.sem_voxel.numel())

    def nbytes(self) -> int:
        """Bytes held in memory by the map's tensors (block table and unknown cells of its blocks included)."""
        arrays = [self.cell_logodds, self.cell_sem, self.sem_voxel, self.colour, self.hits, *self.sem_state.values()]
        return self.blocks.nbytes() + sum(a.numel() * a.element_size() for a in arrays)

    # -- update ------------------------------------------------------------------------------------------------
    def _voxels(self, codes: Tensor) -> Tensor:
        """Cell indices (N,) of codes, allocating the blocks not seen before."""
        cells = self.blocks.index(codes, insert=True)
        grow = self.blocks.cells - self.cell_logodds.numel()
        if grow > 0:
            self.cell_logodds = torch.cat([self.cell_logodds, torch.full((grow,), float("nan"), dtype=torch.float32,
                                                                         device=self.device)])
            self.cell_sem = torch.cat([self.cell_sem, torch.full((grow,), -1, dtype=torch.int32, device=self.device)])
        return cells

    def _update_occupancy(self, cells: Tensor, hit: bool) -> None:
        values = self.cell_logodds[cells]
        fresh = values.isnan()
        self.known += int(fresh.sum())
        self.cell_logodds[cells] = self.occupancy.update(values.masked_fill(fresh, 0.0), hit=hit)

    def _semantic_slots(self, cells: Tensor) -> Tensor:
        slots = self.cell_sem[cells].long()
        new = slots < 0
        count = int(new.sum())
        if count:
            fresh = torch.arange(self.num_semantic, self.num_semantic + count, device=self.device)
            slots[new] = fresh
            self.cell_sem[cells[new]] = fresh.to(torch.int32)
            self.sem_voxel = torch.cat([self.sem_voxel, cells[new].to(torch.int32)])
            self.sem_state = self.fusion.grow(self.sem_state, count)
            self.colour = torch.cat([self.colour, torch.zeros(count, 3, dtype=torch.float32, device=self.device)])
            self.hits = torch.cat([self.hits, torch.zeros(count, dtype=torch.int32, device=self.device)])
        return slots

    def integrate(self, obs: Observation) -> None:
        """The observation's scan at this map's resolution, with its labelled points' probabilities and colours."""
        cloud = obs.unprojected()
        try:
            keys = obs.scan(self.resolution, self.max_range, self.coherence)
        except OutsideTreeError as error:
            raise SemmapError(f"frame {obs.frame.scene}/{obs.frame.frame_id}: {error}") from None
        self.apply(keys, cloud.probs, cloud.rgb, cloud.labelled)

    def insert_scan(self, origin: Tensor, points: Tensor, probs: Tensor | None = None, rgb: Tensor | None = None,
                    labelled: Tensor | None = None, ray_start: Tensor | None = None) -> ScanKeys:
        """Insert one scan: sensor origin (3,), end points (N,3) world metres, class probabilities (N,C),
        colours (N,3) in [0,1], labelled (N,) bool (points whose probabilities count; default all), ray_start
        (N,) optional fractions of the rays other rays of the scan are known to cover (CoherentRays.starts).

        Occupancy: each voxel of the scan is updated once (miss along rays, hit at end points, hit wins).
        Labels: the mean probability vector of the scan's labelled points in a voxel is one measurement.
        """
        keys = scan_keys(origin.to(self.device), points.to(self.device), self.resolution, self.max_range, ray_start)
        self.apply(keys, probs, rgb, labelled)
        return keys

    def apply(self, keys: ScanKeys, probs: Tensor | None = None, rgb: Tensor | None = None,
              labelled: Tensor | None = None) -> None:
        """The updates of one scan whose voxels scan_keys computed (maps of one resolution can share them)."""
        self._elements = self._known_cells = None
        free = self._voxels(keys.free)
        occ = self._voxels(keys.occupied)
        self._update_occupancy(free, hit=False)
        self._update_occupancy(occ, hit=True)
        self.scans += 1
        if probs is None or not occ.numel():
            return
        use = keys.point_voxel >= 0
        if labelled is not None:
            use &= labelled.to(self.device)
        probs = probs.to(self.device)
        group, every = keys.point_voxel, bool(use.all())
        if not every:
            group, probs = group[use], probs[use]
        if not group.numel():
            return
        O = occ.numel()  # sums over all occupied voxels of the scan, then the ones that got labelled points
        total = torch.zeros(O, probs.shape[1], dtype=torch.float32, device=self.device)
        total.index_add_(0, group, probs.to(torch.float32))
        count = torch.bincount(group, minlength=O)
        present = count.nonzero().squeeze(1)
        count = count.index_select(0, present)
        measurement = total.index_select(0, present) / count[:, None]
        slots = self._semantic_slots(occ.index_select(0, present))
        self.fusion.update(self.sem_state, slots, measurement)
        if rgb is not None:
            rgb = rgb.to(self.device, torch.float32)
            colour = torch.zeros(O, 3, dtype=torch.float32, device=self.device)
            colour.index_add_(0, group, rgb if every else rgb[use])
            colour = colour.index_select(0, present)
            seen = self.hits[slots].to(torch.float32)
            self.colour[slots] = (self.colour[slots] * seen[:, None] + colour) / (seen + count)[:, None]
        self.hits[slots] += count.to(torch.int32)

    # -- queries -----------------------------------------------------------------------------------------------
    def known_cells(self) -> Tensor:
        """Cell indices (n,) int64 of the known voxels, in cell order."""
        if self._known_cells is None:
            self._known_cells = (~self.cell_logodds.isnan()).nonzero().squeeze(1)
        return self._known_cells

    @property
    def logodds(self) -> Tensor:
        """(n,) float32 log-odds of the known voxels."""
        return self.cell_logodds[self.known_cells()]

    @property
    def codes(self) -> Tensor:
        """(n,) packed OctoMap keys of the known voxels."""
        return self.blocks.codes(self.known_cells())

    def logodds_at(self, codes: Tensor) -> Tensor:
        """(N,) log-odds of voxels given by packed keys; NaN for voxels the map does not know."""
        cells = self.blocks.index(codes)
        if not self.cell_logodds.numel():
            return torch.full(cells.shape, float("nan"), device=self.device)
        values = self.cell_logodds[cells.clamp_min(0)]
        return values.masked_fill(cells < 0, float("nan"))

    def occupied_mask(self) -> Tensor:
        """(n,) bool over the known voxels."""
        return self.occupancy.occupied(self.logodds)

    def keys(self, cells: Tensor | None = None) -> Tensor:
        """OctoMap keys (n,3) int64 of the known voxels (or of the cells `cells`)."""
        return unpack_keys(self.codes if cells is None else self.blocks.codes(cells))

    def centres(self, cells: Tensor | None = None) -> Tensor:
        return keys_to_coords(self.keys(cells), self.resolution)

    def semantic_occupied(self) -> tuple[Tensor, Tensor]:
        """Cell indices (M,) of occupied voxels that carry labels, and their semantic slots (M,)."""
        slots = torch.arange(self.num_semantic, device=self.device)
        cells = self.sem_voxel.long()
        keep = self.occupancy.occupied(self.cell_logodds[cells])
        return cells[keep], slots[keep]

    def elements(self) -> MapElements:
        """Occupied labelled voxels: centres (float64), fused labels, confidence, mean colour, probabilities."""
        if self._elements is None:
            cells, slots = self.semantic_occupied()
            state = {k: v[slots] for k, v in self.sem_state.items()}
            label, conf = self.fusion.labels(state)
            self._elements = MapElements(self.centres(cells), label, conf, self.colour[slots], size=self.resolution,
                                         probs=self.fusion.probabilities(state))
        return self._elements

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        """Each occupied labelled voxel drawn as a square of its projected size (z-buffered)."""
        return render_elements(self.elements(), K, T_wc, height, width, probabilities)

    def statistics(self) -> dict:
        """Occupied, labelled and known voxels, allocated cells, the pruned octree's size, bytes per occupied voxel."""
        voxels = int(self.occupied_mask().sum())
        tree = prune(self.keys(), self.logodds)
        return {"voxels": voxels, "labelled_voxels": int(self.semantic_occupied()[0].numel()),
                "known_voxels": len(self), "cells": self.blocks.cells, "octree": {"leaves": tree.leaves, "nodes": tree.nodes,
                                                      "bytes": tree.nbytes()},
                "bytes_per_occupied_voxel": self.nbytes() / max(1, voxels)}

    def export(self, folder: Path, name: str) -> list[Path]:
        """name.npz (our semantic map file), name.ply (voxel centres), and if write_octomap name.bt (OctoMap's
        occupancy) and name.ot (a ColorOcTree in class colours)."""
        from semmap.mapping.export import save_npz, write_bt, write_ot, write_ply

        folder = Path(folder)
        e = self.elements()
        paths = [save_npz(folder / f"{name}.npz", self),
                 write_ply(folder / f"{name}.ply", e.positions, e.labels, e.colours, e.confidence, self.palette)]
        if self.write_octomap:
            paths += [write_bt(folder / f"{name}.bt", self), write_ot(folder / f"{name}.ot", self, self.palette)]
        return paths

    def semantic_probabilities(self, slots: Tensor) -> Tensor:
        return self.fusion.probabilities({k: v[slots] for k, v in self.sem_state.items()})
