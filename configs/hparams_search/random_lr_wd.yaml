# @package _global_
# python train.py hparams_search=random_lr_wd [experiment=...] output_dir=DIR
# The paper's search (section 3.4): learning rate and L2 weight sampled at random ten times (log-uniform here),
# each trial trained and validated; the best validation mean per-class accuracy wins. Hydra multirun: trial
# k runs in DIR/k; at the end DIR/search_summary.{json,md,png} hold the table and the best setting.
# Fewer trials: search.trial=range(0,3)
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      search.trial: range(0,10)
  callbacks:
    search_summary:
      _target_: semmap.tasks.search.SearchSummary
      metric: best_val_mean_class_acc

output_dir: outputs/search/${now:%Y-%m-%d}/${now:%H-%M-%S}

search:
  trial: 0
  seed: 0
  lr: [1.0e-4, 1.0e-2]             # log-uniform range of the learning rate
  weight_decay: [1.0e-6, 1.0e-3]   # log-uniform range of the L2 weight

optimizer:
  lr: ${semmap.loguniform:${search.lr},${search.seed},${search.trial},lr}
  weight_decay: ${semmap.loguniform:${search.weight_decay},${search.seed},${search.trial},weight_decay}
