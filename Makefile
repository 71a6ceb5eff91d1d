# semmap: `make demo` and `make test` are all a new user needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.semmap-installed
DEMO_DIR ?= outputs/demo

.PHONY: install demo test bench clean

install: $(STAMP)

# Re-installs only when the package definition changed; otherwise this is a no-op.
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=24"
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

DEMO_CKPT := $(DEMO_DIR)/train/checkpoints/last.ckpt

# About 11 minutes on 2 cores the first time (2 of them to render the 25 synthetic scenes), about 8.5 after.
demo: install
	$(PY) evaluate.py task=inspect data=synthetic output_dir=$(DEMO_DIR)/inspect
	$(PY) train.py experiment=mobilenet_rgbd_w05 output_dir=$(DEMO_DIR)/train
	$(PY) evaluate.py task=segmentation ckpt_path=$(DEMO_CKPT) task.split=test data.every_n=2 \
		output_dir=$(DEMO_DIR)/segmentation
	# scene0023_00 (a bedroom) is one of the five test rooms of the default split (train 0-14, val 15-19, test 20-24)
	$(PY) evaluate.py task=maps labels=segmenter ckpt_path=$(DEMO_CKPT) task.scenes=[scene0023_00] poses=orb \
		map.skip=2 task.threads=1 task.inference_eval_frames=6 task.heldout_frames=6 output_dir=$(DEMO_DIR)/maps
	# per-frame class-id PNGs and overlays of the same room (every 10th frame), in the layout labels=files reads
	$(PY) evaluate.py task=predict ckpt_path=$(DEMO_CKPT) task.scenes=[scene0023_00] data.every_n=10 \
		output_dir=$(DEMO_DIR)/predict

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) -m benchmarks

clean:
	rm -rf outputs multirun .pytest_cache
