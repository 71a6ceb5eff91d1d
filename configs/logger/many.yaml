# Several loggers at once: a mapping of named logger nodes (logger.NAME=null drops one). Images go to the first
# that takes them (TensorBoard).
defaults:
  - tensorboard@tensorboard
  - csv@csv
