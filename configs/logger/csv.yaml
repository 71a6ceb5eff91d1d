# CSV: DIR/csv/metrics.csv, one row per logged step (Lightning's CSVLogger)
_target_: lightning.pytorch.loggers.CSVLogger
save_dir: ${output_dir}   # the train task points this at the run folder
name: csv
version: ""
