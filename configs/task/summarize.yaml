# @package _global_
# python evaluate.py task=summarize task.runs=[DIR/0,DIR/1,...] output_dir=OUT
# task=maps runs of separate scenes merged into the report one run over all of them writes (OUT/report.json with
# the same keys, report.md, report.html): 2D scores from the scenes' merged confusions, other figures combined.
# The per-scene runs, e.g. on two workers (a cluster: hydra/launcher=submitit_slurm or ray):
#   python evaluate.py -m task=maps hydra/launcher=joblib hydra.launcher.n_jobs=2 \
#       task.scenes=[scene0020_00],[scene0021_00] ... output_dir=DIR          (DIR/0, DIR/1)
task:
  name: summarize
  run:
    _target_: semmap.tasks.summarize.run
    _partial_: true
  runs: null        # folders of finished task=maps runs (any scenes, the same settings)
  figures: true
