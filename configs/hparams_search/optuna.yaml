# @package _global_
# python train.py hparams_search=optuna [experiment=...] output_dir=DIR [hydra.sweeper.n_trials=N]
# Learning rate and L2 weight searched by Optuna's TPE sampler through hydra-optuna-sweeper: each trial trains and
# returns the optimised metric (the best validation mean per-class accuracy), the sampler proposes the next. Trial k
# runs in DIR/k; a trial stopped by a user error is recorded as failed (DIR/k/failed.txt) and the sweep goes on.
# At the end DIR/optimization_results.yaml (Optuna's best) and DIR/search_summary.{json,md,png} (every trial).
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/mean_class_acc

hydra:
  mode: MULTIRUN
  sweeper:
    storage: null
    study_name: semmap_lr_wd
    n_jobs: 1
    direction: maximize
    n_trials: 10
    max_failure_rate: 1.0   # failed trials are recorded, not fatal
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 5   # random trials before TPE models the scores
    params:
      optimizer.lr: tag(log, interval(1.0e-4, 1.0e-2))
      optimizer.weight_decay: tag(log, interval(1.0e-6, 1.0e-3))
  callbacks:
    search_summary:
      _target_: semmap.tasks.search.SearchSummary
      metric: best_val_mean_class_acc

output_dir: outputs/search/${now:%Y-%m-%d}/${now:%H-%M-%S}
