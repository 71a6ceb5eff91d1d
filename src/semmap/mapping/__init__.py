"""Map builders: single-view point maps, multi-view fusion over map points, Bayesian voxel/octree maps."""
