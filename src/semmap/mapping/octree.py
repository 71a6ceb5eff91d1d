"""The octree view of a voxel map: children with one value are pruned into their parent, as OctoMap does."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from semmap.geometry.voxel_keys import TREE_DEPTH

NODE_BYTES = 16  # OctoMap's OcTreeNode on a 64-bit machine: float log-odds + pointer to the children array
CHILDREN_BYTES = 8 * 8  # an inner node's array of 8 child pointers


@dataclass
class OctreeView:
    """Node counts of the pruned octree and its leaves at every depth.

    leaves_per_depth[d] (int) leaves at tree depth d (16 = finest voxels); inner (int) inner nodes, root
    included; leaf_keys / leaf_depth / leaf_values: the leaves (keys at their own depth, i.e. voxel key >> (16-d)).
    """

    leaves_per_depth: dict[int, int]
    inner: int
    leaf_keys: Tensor
    leaf_depth: Tensor
    leaf_values: Tensor

    @property
    def leaves(self) -> int:
        return sum(self.leaves_per_depth.values())

    @property
    def nodes(self) -> int:
        return self.leaves + self.inner

    def nbytes(self) -> int:
        """Memory of this tree laid out as OctoMap lays out an OcTree (nodes plus children arrays)."""
        return self.nodes * NODE_BYTES + self.inner * CHILDREN_BYTES


def prune(keys: Tensor, values: Tensor) -> OctreeView:
    """Collapse every 8 sibling leaves holding the same value into their parent, bottom up.

    keys (N,3) int64 voxel keys (0..65535), values (N,) float32 (e.g. log-odds). A parent collapses when all 8
    children exist, are leaves and hold exactly equal values (OctoMap's isNodeCollapsible); otherwise it is an
    inner node. Counts match OctoMap's getNumLeafNodes / size for a tree holding the same leaves.
    """
    keys, values = keys.to(torch.int64), values.to(torch.float32)
    is_leaf = torch.ones(keys.shape[0], dtype=torch.bool)
    leaves_per_depth: dict[int, int] = {}
    out_keys, out_depth, out_values = [], [], []
    inner = 0
    for depth in range(TREE_DEPTH, 0, -1):
        if keys.shape[0] == 0:
            break
        parent = keys >> 1
        code = (parent[:, 0] << 32) | (parent[:, 1] << 16) | parent[:, 2]
        uniq, group = torch.unique(code, return_inverse=True)
        G = uniq.numel()
        count = torch.bincount(group, minlength=G)
        all_leaves = torch.zeros(G, dtype=torch.int64).index_add_(0, group, is_leaf.long()) == count
        vmin = torch.full((G,), float("inf")).scatter_reduce(0, group, values, reduce="amin")
        vmax = torch.full((G,), -float("inf")).scatter_reduce(0, group, values, reduce="amax")
        collapse = (count == 8) & all_leaves & (vmin == vmax)
        stays = ~collapse[group]  # children of parents that stay inner are final nodes
        leaf_here = stays & is_leaf
        leaves_per_depth[depth] = int(leaf_here.sum())
        inner += int((stays & ~is_leaf).sum())
        out_keys.append(keys[leaf_here])
        out_depth.append(torch.full((int(leaf_here.sum()),), depth, dtype=torch.int64))
        out_values.append(values[leaf_here])
        keys = torch.stack([uniq >> 32, (uniq >> 16) & 0xFFFF, uniq & 0xFFFF], dim=1)
        values = torch.where(collapse, vmin, vmax)  # an inner node holds its largest child (OctoMap's rule)
        is_leaf = collapse
    if keys.shape[0]:  # the root
        if bool(is_leaf[0]):
            leaves_per_depth[0] = 1
            out_keys.append(keys)
            out_depth.append(torch.zeros(1, dtype=torch.int64))
            out_values.append(values)
        else:
            inner += 1
    return OctreeView({d: n for d, n in sorted(leaves_per_depth.items()) if n}, inner,
                      torch.cat(out_keys) if out_keys else torch.empty(0, 3, dtype=torch.int64),
                      torch.cat(out_depth) if out_depth else torch.empty(0, dtype=torch.int64),
                      torch.cat(out_values) if out_values else torch.empty(0))
