"""Pure tensor functions: projection, rigid transforms, alignment, voxel keys."""
