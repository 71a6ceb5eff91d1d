"""Small helpers shared by every layer: file IO with clear errors, atomic writes, progress."""
