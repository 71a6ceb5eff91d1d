#!/usr/bin/env python
"""Evaluate, inspect, export: python evaluate.py task=<name> [key=value ...] (see configs/evaluate.yaml)."""

import hydra
from omegaconf import DictConfig

from semmap.tasks.runner import guarded_main, run_task


@hydra.main(version_base="1.3", config_path="configs", config_name="evaluate")
def main(cfg: DictConfig):
    return run_task(cfg)


if __name__ == "__main__":
    guarded_main(main)
