"""The configs as the command line composes them, for benchmarks that measure what a user runs."""

from __future__ import annotations

from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def composed(config: str, overrides: list[str]):
    """configs/<config>.yaml with `overrides`, as `evaluate.py` / `train.py` would compose it."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIGS), version_base=None):
        return compose(config, overrides=overrides)
