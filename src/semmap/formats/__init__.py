"""File formats shared by several layers (bottom layer: depends only on types, geometry, utils)."""
