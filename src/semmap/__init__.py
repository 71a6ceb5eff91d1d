"""semmap: 3D semantic maps from RGB-D video."""

__version__ = "0.1.0"
