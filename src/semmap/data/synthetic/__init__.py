"""The embedded default data: procedural furnished rooms rendered along camera paths, in ScanNet's layout."""

from semmap.data.synthetic.generate import SyntheticScenes, default_cache_dir, generate_scenes

__all__ = ["SyntheticScenes", "default_cache_dir", "generate_scenes"]
