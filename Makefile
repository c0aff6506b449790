# Two commands: `make demo` and `make test`. Both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# The CPU build of torch kept on these machines; an unpinned torch pulls a CUDA build.
TORCH := torch==2.13.0

.PHONY: demo test lint bench bench-learning sample-logs checkpoint clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	bash scripts/ensure_syslibs.sh
	$(BIN)/pip install -q $(TORCH)
	$(BIN)/pip install -q -e '.[viewers]'
	touch $@

$(DEV_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

demo: $(STAMP)
	$(BIN)/semanticflow demo sample_logs --out demo_out --checkpoint checkpoints/tiny.pt

test: $(DEV_STAMP)
	$(BIN)/python -m pytest -q

lint: $(DEV_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulator.py
	$(BIN)/python benchmarks/bench_reading.py
	$(BIN)/python benchmarks/bench_av2.py
	$(BIN)/python benchmarks/bench_coarse.py
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_eval.py
	$(BIN)/python benchmarks/bench_rerun.py
	$(BIN)/python benchmarks/bench_train.py

# Can the network learn? tiny_sup on 48 simulated scenes, scored on held-out seeds (~15 min).
bench-learning: $(STAMP)
	$(BIN)/python benchmarks/bench_learning.py --preset tiny_sup --steps 1200

# Regenerates sample_logs/ exactly (same seeds -> byte-identical files).
sample-logs: $(STAMP)
	$(BIN)/semanticflow simulate sample_logs --scenes 2 --frames 8 --seed 7

# Retrains the shipped checkpoints/tiny.pt (docs/model.md, "The recipe"): 80 varied
# simulated scenes of 6 frames (training seeds, family 11000; sensors vlp32/av2/kitti,
# traffic density, speeds and noise drawn per scene), pseudo-labelled, then 3500
# self-supervised steps validated every 250 on 4 scenes of family 12000; the best
# validation checkpoint is shipped (about 80 minutes on 2 CPU cores). Interrupted? Run it
# again: simulation and training resume, finished labels are kept.
DATA := runs/v2
TRAIN_DATA := $(DATA)/train_11000_80x6v
VAL_DATA := $(DATA)/val_12000_4x6v
checkpoint: $(STAMP)
	$(BIN)/semanticflow simulate $(TRAIN_DATA) --scenes 80 --frames 6 --seed 11000 --vary
	$(BIN)/semanticflow simulate $(VAL_DATA) --scenes 4 --frames 6 --seed 12000 --vary
	for f in $(TRAIN_DATA)/scene_???.h5; do \
	  [ -f $${f%.h5}.labels.h5 ] || $(BIN)/semanticflow label $$f || exit 1; done
	if [ -f $(DATA)/tiny/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --data $(TRAIN_DATA) --val $(VAL_DATA) --preset tiny \
	  --out $(DATA)/tiny $$R
	$(BIN)/semanticflow export-checkpoint $(DATA)/tiny/best.pt checkpoints/tiny.pt

clean:
	rm -rf $(VENV) demo_out .pytest_cache
