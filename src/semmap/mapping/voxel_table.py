"""A vectorised open-addressing hash table from packed voxel keys to dense indices: a voxel map's storage."""

from __future__ import annotations

import math

import torch
from torch import Tensor

EMPTY = -1  # marks a free hash slot; packed keys are never negative
_HASH_MULT = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed int64 (Fibonacci hashing)


def hash_slots(codes: Tensor, bits: int) -> Tensor:
    """(N,) int64 codes -> home slots (N,) in 0 .. 2**bits - 1 (multiplicative hashing, top bits)."""
    return ((codes * _HASH_MULT) >> (64 - bits)) & ((1 << bits) - 1)


class VoxelHashTable:
    """Open-addressing hash table (linear probing) from packed voxel keys to dense indices 0..n-1.

    Whole batches are looked up and inserted at once with tensor operations; the dense index lets the caller
    keep per-voxel data in compact arrays. Keys are never removed.
    """

    def __init__(self, capacity: int = 1 << 16, device=None, max_load: float = 0.5):
        bits = max(4, math.ceil(math.log2(max(int(capacity), 16))))
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.max_load = float(max_load)
        self._alloc(bits)
        self.codes = torch.empty(0, dtype=torch.int64, device=self.device)  # dense: index -> code

    def _alloc(self, bits: int) -> None:
        self.bits = bits
        self.slot_code = torch.full((1 << bits,), EMPTY, dtype=torch.int64, device=self.device)
        self.slot_index = torch.full((1 << bits,), -1, dtype=torch.int32, device=self.device)

    def __len__(self) -> int:
        return int(self.codes.numel())

    @property
    def capacity(self) -> int:
        return 1 << self.bits

    def nbytes(self) -> int:
        return self.slot_code.numel() * 8 + self.slot_index.numel() * 4 + self.codes.numel() * 8

    def _probe(self, codes: Tensor, insert: bool, given: Tensor | None = None) -> Tensor:
        """Indices (N,) of unique codes; new codes get fresh indices when insert (or `given` ones), else -1."""
        out = torch.full(codes.shape, -1, dtype=torch.int64, device=self.device)
        pending = torch.arange(codes.numel(), device=self.device)
        slot = hash_slots(codes, self.bits)
        mask = self.capacity - 1
        new_codes = []
        n = len(self)
        while pending.numel():
            want = codes[pending]
            here = self.slot_code[slot]
            done = here == want
            if done.any():
                out[pending[done]] = self.slot_index[slot[done]].long()
            empty = here == EMPTY
            if insert:
                if empty.any():
                    e_idx = empty.nonzero().squeeze(1)
                    claim_slot, claim_code = slot[e_idx], want[e_idx]
                    self.slot_code[claim_slot] = claim_code  # keys racing for one slot: one of them wins
                    won = self.slot_code[claim_slot] == claim_code
                    won_slot = claim_slot[won]
                    fresh = torch.arange(n, n + won_slot.numel(), device=self.device) if given is None else \
                        given[pending[e_idx[won]]]
                    self.slot_index[won_slot] = fresh.to(torch.int32)
                    out[pending[e_idx[won]]] = fresh
                    new_codes.append(claim_code[won])
                    n += won_slot.numel()
                    done[e_idx[won]] = True
                advance = ~done & ~empty  # losers of a race re-read their slot, now taken
            else:
                done = done | empty  # absent: stays -1
                advance = ~done
            keep = ~done
            slot = torch.where(advance, (slot + 1) & mask, slot)[keep]
            pending = pending[keep]
        if new_codes and given is None:
            self.codes = torch.cat([self.codes] + new_codes)
        return out

    @classmethod
    def from_codes(cls, codes: Tensor, device=None, max_load: float = 0.5) -> "VoxelHashTable":
        """A table holding `codes` (unique) at dense indices 0..n-1 in their order."""
        table = cls(max(16, int(codes.numel() / max_load) + 1), device, max_load)
        table.codes = codes.to(table.device, torch.int64)
        if codes.numel():
            table._probe(table.codes, insert=True, given=torch.arange(codes.numel(), device=table.device))
        return table

    def lookup(self, codes: Tensor) -> Tensor:
        """Dense indices (N,) of codes (any, duplicates allowed), -1 where absent."""
        return self._probe(codes.to(self.device, torch.int64), insert=False)

    def insert(self, codes: Tensor) -> Tensor:
        """Dense indices (N,) of unique codes, adding the new ones (indices len(self) ..)."""
        codes = codes.to(self.device, torch.int64)
        needed = len(self) + codes.numel()
        if needed > self.max_load * self.capacity:
            self._rehash(needed)
        return self._probe(codes, insert=True)

    def _rehash(self, needed: int) -> None:
        bits = self.bits
        while needed > self.max_load * (1 << bits):
            bits += 1
        self._alloc(bits)
        if self.codes.numel():  # every code keeps its dense index
            self._probe(self.codes, insert=True, given=torch.arange(self.codes.numel(), device=self.device))
