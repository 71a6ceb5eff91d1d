#!/usr/bin/env python
"""Train a segmenter: python train.py [experiment=NAME] [key=value ...] (see configs/train.yaml)."""

import hydra
from omegaconf import DictConfig

from semmap.tasks.runner import guarded_main, run_task
from semmap.tasks.search import register_resolvers

register_resolvers()  # ${semmap.loguniform:...} of the hyperparameter search


@hydra.main(version_base="1.3", config_path="configs", config_name="train")
def main(cfg: DictConfig):
    return run_task(cfg)


if __name__ == "__main__":
    guarded_main(main)
