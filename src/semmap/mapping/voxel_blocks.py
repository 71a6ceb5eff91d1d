"""Voxels stored in blocks of B x B x B cells: a small hash table of blocks, dense per-cell arrays behind it.

Free space seen by a depth camera is contiguous, so a block of 4^3 voxels is mostly known once any of it is
(74% of the allocated cells at 0.02 m on real 7-Scenes frames); a per-cell array then costs a few bytes per known
voxel, where a hash table over single voxels costs its slots and keys (about 60 B per voxel at load 0.25-0.5).
This is the layout of voxel hashing (Niessner et al. 2013) and voxblox, with OctoMap's keys.
"""

from __future__ import annotations

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.mapping.voxel_table import VoxelHashTable


class VoxelBlocks:
    """Packed OctoMap voxel codes <-> cell indices block * B^3 + offset (offset x-major inside the block).

    block_bits b: blocks of B = 2**b voxels per axis. Blocks are allocated as they are first touched and never
    removed, so a voxel's cell index never changes; `cells` counts the allocated cells (known or not).
    """

    def __init__(self, block_bits: int = 2, device=None, capacity: int = 1 << 10):
        if not 0 <= int(block_bits) <= 5:
            raise ConfigError(f"map block_bits must lie in 0..5 (blocks of 1 to 32 voxels a side), got {block_bits}")
        self.bits = int(block_bits)
        side = (1 << self.bits) - 1
        self._low = (side << 32) | (side << 16) | side  # the in-block bits of a packed code
        self.block_cells = 1 << (3 * self.bits)
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.table = VoxelHashTable(capacity, self.device)  # block code -> block index

    @property
    def cells(self) -> int:
        return len(self.table) * self.block_cells

    @property
    def blocks(self) -> int:
        return len(self.table)

    def nbytes(self) -> int:
        return self.table.nbytes()

    def restore(self, block_codes: Tensor) -> None:
        """Allocate blocks (unique block codes, a saved map's `table.codes`) at indices 0.. in their order."""
        self.table = VoxelHashTable.from_codes(block_codes.to(self.device, torch.int64), self.device)

    def _split(self, codes: Tensor) -> tuple[Tensor, Tensor]:
        """(N,) codes -> block codes (N,) and offsets (N,) in 0 .. B^3 - 1."""
        b, side = self.bits, (1 << self.bits) - 1
        offset = (((codes >> 32) & side) << (2 * b)) | (((codes >> 16) & side) << b) | (codes & side)
        return codes & ~self._low, offset

    def index(self, codes: Tensor, insert: bool = False) -> Tensor:
        """Cell indices (N,) int64 of codes (any, duplicates allowed); -1 for voxels of absent blocks unless
        insert, which allocates their blocks (the new cells are appended)."""
        codes = codes.to(self.device, torch.int64)
        block_codes, offset = self._split(codes)
        block = self.table.lookup(block_codes)
        if insert:
            missing = block < 0
            if bool(missing.any()):
                new = torch.unique(block_codes[missing])
                self.table.insert(new)
                block[missing] = self.table.lookup(block_codes[missing])
        cell = block * self.block_cells + offset
        return torch.where(block >= 0, cell, torch.full_like(cell, -1))

    def codes(self, cells: Tensor) -> Tensor:
        """Packed codes (N,) of cell indices (N,)."""
        cells = cells.to(self.device, torch.int64)
        b, side = self.bits, (1 << self.bits) - 1
        offset = cells & (self.block_cells - 1)
        low = (((offset >> (2 * b)) & side) << 32) | (((offset >> b) & side) << 16) | (offset & side)
        return self.table.codes[cells >> (3 * b)] | low
