"""A sparse semantic occupancy map: OctoMap's log-odds occupancy per voxel, labels fused per occupied voxel."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from semmap.errors import ConfigError, SemmapError
from semmap.geometry.scan import OutsideTreeError, ScanKeys, scan_keys
from semmap.geometry.voxel_keys import keys_to_coords, unpack_keys
from semmap.mapping.fusion import BayesFusion, MaxFusion
from semmap.mapping.occupancy import OccupancyModel
from semmap.mapping.octree import prune
from semmap.classes import PALETTE
from semmap.mapping.protocol import MapElements, Rendering, render_elements
from semmap.observation import Observation
from semmap.mapping.voxel_table import VoxelHashTable


class VoxelMap:
    """Voxels in a hash table keyed by OctoMap keys; dense per-voxel arrays behind it.

    Every voxel a ray passes or ends in has a log-odds occupancy (`logodds`, float32). Voxels that received at
    least one labelled end point also have a semantic slot (`sem_index` >= 0) into the fusion's state and the
    mean colour of the points that hit them. `insert_scan` is one scan, updated as OctoMap's insertPointCloud;
    `integrate` takes an observation's scan (shared with the other maps of its resolution).

    coherence: None casts every ray whole (OctoMap's voxels exactly) or a CoherentRays; write_octomap: export
    also writes the occupancy as an OctoMap .bt file and the semantic map as a ColorOcTree .ot file.
    """

    palette = PALETTE  # (K,3) uint8 class colours of its exports (task=maps sets the data's class set's)

    def __init__(self, resolution: float, fusion: BayesFusion | MaxFusion, occupancy: OccupancyModel | None = None,
                 max_range: float = -1.0, device=None, capacity: int = 1 << 12, coherence=None,
                 write_octomap: bool = False):
        if not resolution > 0:
            raise ConfigError(f"map resolution must be positive, got {resolution}")
        self.resolution = float(resolution)
        self.fusion = fusion
        self.occupancy = occupancy or OccupancyModel()
        self.max_range = float(max_range)
        self.coherence = coherence
        self.write_octomap = bool(write_octomap)
        self._elements: MapElements | None = None
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.table = VoxelHashTable(capacity, self.device)
        self.logodds = torch.empty(0, dtype=torch.float32, device=self.device)
        self.sem_index = torch.empty(0, dtype=torch.int32, device=self.device)
        self.sem_voxel = torch.empty(0, dtype=torch.int64, device=self.device)  # semantic slot -> voxel index
        self.sem_state = fusion.init(0, self.device)
        self.colour = torch.empty(0, 3, dtype=torch.float32, device=self.device)
        self.hits = torch.empty(0, dtype=torch.int32, device=self.device)
        self.scans = 0

    # -- sizes -------------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.table)

    @property
    def num_semantic(self) -> int:
        return int(self.sem_voxel.numel())

    def nbytes(self) -> int:
        """Bytes held in memory by the map's tensors (hash table included)."""
        arrays = [self.logodds, self.sem_index, self.sem_voxel, self.colour, self.hits, *self.sem_state.values()]
        return self.table.nbytes() + sum(a.numel() * a.element_size() for a in arrays)

    # -- update ------------------------------------------------------------------------------------------------
    def _voxels(self, codes: Tensor) -> Tensor:
        index = self.table.insert(codes)
        grow = len(self.table) - self.logodds.numel()
        if grow > 0:
            self.logodds = torch.cat([self.logodds, torch.zeros(grow, dtype=torch.float32, device=self.device)])
            self.sem_index = torch.cat([self.sem_index, torch.full((grow,), -1, dtype=torch.int32,
                                                                   device=self.device)])
        return index

    def _semantic_slots(self, voxels: Tensor) -> Tensor:
        slots = self.sem_index[voxels].long()
        new = slots < 0
        count = int(new.sum())
        if count:
            fresh = torch.arange(self.num_semantic, self.num_semantic + count, device=self.device)
            slots[new] = fresh
            self.sem_index[voxels[new]] = fresh.to(torch.int32)
            self.sem_voxel = torch.cat([self.sem_voxel, voxels[new]])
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
        self._elements = None
        free = self._voxels(keys.free)
        occ = self._voxels(keys.occupied)
        self.logodds[free] = self.occupancy.update(self.logodds[free], hit=False)
        self.logodds[occ] = self.occupancy.update(self.logodds[occ], hit=True)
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
    def occupied_mask(self) -> Tensor:
        """(n,) bool over all voxels."""
        return self.occupancy.occupied(self.logodds)

    def keys(self, index: Tensor | None = None) -> Tensor:
        """OctoMap keys (n,3) int64 of all voxels (or of `index`)."""
        codes = self.table.codes if index is None else self.table.codes[index]
        return unpack_keys(codes)

    def centres(self, index: Tensor | None = None) -> Tensor:
        return keys_to_coords(self.keys(index), self.resolution)

    def semantic_occupied(self) -> tuple[Tensor, Tensor]:
        """Voxel indices (M,) of occupied voxels that carry labels, and their semantic slots (M,)."""
        slots = torch.arange(self.num_semantic, device=self.device)
        voxels = self.sem_voxel
        keep = self.occupancy.occupied(self.logodds[voxels])
        return voxels[keep], slots[keep]

    def elements(self) -> MapElements:
        """Occupied labelled voxels: centres (float64), fused labels, confidence, mean colour, probabilities."""
        if self._elements is None:
            voxels, slots = self.semantic_occupied()
            state = {k: v[slots] for k, v in self.sem_state.items()}
            label, conf = self.fusion.labels(state)
            self._elements = MapElements(self.centres(voxels), label, conf, self.colour[slots], size=self.resolution,
                                         probs=self.fusion.probabilities(state))
        return self._elements

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        """Each occupied labelled voxel drawn as a square of its projected size (z-buffered)."""
        return render_elements(self.elements(), K, T_wc, height, width, probabilities)

    def statistics(self) -> dict:
        """Occupied, labelled and known voxels, the pruned octree's size, bytes per occupied voxel."""
        voxels = int(self.occupied_mask().sum())
        tree = prune(self.keys(), self.logodds)
        return {"voxels": voxels, "labelled_voxels": int(self.semantic_occupied()[0].numel()),
                "known_voxels": len(self), "octree": {"leaves": tree.leaves, "nodes": tree.nodes,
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
