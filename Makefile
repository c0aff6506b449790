# Two commands: `make demo` and `make test`. Both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# The CPU build of torch kept on these machines; an unpinned torch pulls a CUDA build.
TORCH := torch==2.13.0

.PHONY: demo test lint bench sample-logs checkpoint clean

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

# Regenerates sample_logs/ exactly (same seeds -> byte-identical files).
sample-logs: $(STAMP)
	$(BIN)/semanticflow simulate sample_logs --scenes 2 --frames 8 --seed 7

# Retrains the shipped checkpoints/tiny.pt (about 10 minutes on 2 CPU cores).
checkpoint: $(STAMP)
	$(BIN)/semanticflow simulate runs/train_data --scenes 4 --frames 20 --seed 100
	$(BIN)/semanticflow train --data runs/train_data --preset tiny --out runs/tiny
	$(BIN)/semanticflow export-checkpoint runs/tiny/last.pt checkpoints/tiny.pt

clean:
	rm -rf $(VENV) demo_out .pytest_cache
