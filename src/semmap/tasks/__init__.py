"""What train.py and evaluate.py run: one module per task, each with run(cfg, output_dir) -> report."""
