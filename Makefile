# Two commands: `make demo` and `make test`. Both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# The CPU build of torch kept on these machines; an unpinned torch pulls a CUDA build.
TORCH := torch==2.13.0

.PHONY: demo test lint known-bugs mutation mutation-sample bench bench-learning sample-logs checkpoint checkpoint-sim checkpoint-varied checkpoint-mix table3 clean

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

# Two workers, one BLAS/OpenMP thread each (torch's threads would fight over the two
# cores); tests that share a fixed port are grouped onto one worker (docs/testing.md).
test: $(DEV_STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadgroup

# Plants six known bugs, one at a time, in a copy of the tree: each must fail its test.
known-bugs: $(DEV_STAMP)
	$(BIN)/python scripts/known_bugs.py

# Mutation testing of losses/, eval/, coarse/ and data/ (docs/testing.md); hours, not CI.
# Resumes where it stopped; `rm -rf mutants` starts over.
mutation: $(DEV_STAMP)
	$(BIN)/pip install -q -e '.[dev,mutation]'
	SEMANTICFLOW_SHARED=$(abspath ../shared) OMP_NUM_THREADS=1 $(BIN)/mutmut run --max-children 2 || true
	$(BIN)/python scripts/mutation_report.py --survivors mutants/survivors.md

# The same on a seeded sample of 150 mutants per package (an estimate, ±5 points; ~1 h).
mutation-sample: $(DEV_STAMP)
	$(BIN)/pip install -q -e '.[dev,mutation]'
	SEMANTICFLOW_SHARED=$(abspath ../shared) $(BIN)/python scripts/mutation_sample.py --per-package 150
	$(BIN)/python scripts/mutation_report.py --sample --survivors mutants/survivors.md

lint: $(DEV_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulator.py
	$(BIN)/python benchmarks/bench_reading.py
	$(BIN)/python benchmarks/bench_av2.py
	$(BIN)/python benchmarks/bench_coarse.py
	$(BIN)/python benchmarks/bench_coarse_speed.py
	$(BIN)/python benchmarks/bench_ground.py
	$(BIN)/python benchmarks/bench_dataset.py
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_tracks.py
	$(BIN)/python benchmarks/bench_eval.py
	$(BIN)/python benchmarks/bench_rerun.py
	$(BIN)/python benchmarks/bench_train.py
	$(BIN)/python benchmarks/bench_targets.py
	$(BIN)/python benchmarks/bench_real.py
	$(BIN)/python benchmarks/bench_cli.py
	$(BIN)/python benchmarks/bench_servers.py

# Can the network learn? tiny_sup on 48 simulated scenes, scored on held-out seeds (~15 min).
bench-learning: $(STAMP)
	$(BIN)/python benchmarks/bench_learning.py --preset tiny_sup --steps 1200

# Regenerates sample_logs/ exactly (same seeds -> byte-identical files).
sample-logs: $(STAMP)
	$(BIN)/semanticflow simulate sample_logs --scenes 2 --frames 8 --seed 7

# The simulator-only model, checkpoints/tiny_sim.pt (the shipped tiny.pt before real
# sweeps; `make checkpoint` starts from it): 64 simulated scenes of 8 frames with the
# default street and sensor (training seeds, family 11000), pseudo-labelled, then 4500
# self-supervised steps of the tiny preset (the cost volume; the cluster loss pulled to
# each cluster's rigid fit to t+1) validated every 250 on 3 scenes of family 12000
# (about 67 minutes of training on 2 CPU cores, after about 8 minutes of pseudo-labels and
# 3 of pair caching); then every saved checkpoint is scored on 48 more validation scenes
# of family 12000 and the best exported (`semanticflow select`, about 30 minutes for 18
# checkpoints). Interrupted? Run it again: simulation, labels and training resume.
TRAIN_DATA := runs/learning/train_11000_64x8
VAL_DATA := runs/learning/val_12000_3x8
SELECT_DATA := runs/learning/val_12100_12x8 runs/learning/val_12200_36x8
checkpoint-sim: $(STAMP)
	$(BIN)/semanticflow simulate $(TRAIN_DATA) --scenes 64 --frames 8 --seed 11000
	$(BIN)/semanticflow simulate $(VAL_DATA) --scenes 3 --frames 8 --seed 12000
	$(BIN)/semanticflow simulate runs/learning/val_12100_12x8 --scenes 12 --frames 8 --seed 12100
	$(BIN)/semanticflow simulate runs/learning/val_12200_36x8 --scenes 36 --frames 8 --seed 12200
	$(BIN)/semanticflow label $(TRAIN_DATA)/scene_???.h5
	if [ -f runs/tiny_shipped/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --data $(TRAIN_DATA) --val $(VAL_DATA) --preset tiny \
	  --steps 4500 --out runs/tiny_shipped $$R
	$(BIN)/semanticflow select runs/tiny_shipped --val $(SELECT_DATA) \
	  --out checkpoints/tiny_sim.pt --json runs/tiny_shipped/select.json

# The shipped checkpoints/tiny.pt, in two stages (checkpoints/README.md).
# 1. checkpoints/tiny_teacher.pt (the shipped model until 2026-12-24): tiny_sim.pt
# fine-tuned self-supervised on real sweeps pooled with simulated ones: KITTI 00 frames
# 0-19 (20-29 are held out for validation), converted and pseudo-labelled, beside the 64
# default scenes and 32 scenes of the real-looking street (simulate --street real, family
# 11000's range), drawn 0.4 / 0.3 / 0.3 per step, 1200 steps at lr 1e-3
# (checkpoints/tiny.json: rigid cluster targets polished point-to-plane, slow movers
# found by the ratio test over t ± 4 frames, a 35.2 m grid at inference).
# 2. checkpoints/tiny.pt: tiny_teacher.pt distilled from its own refined, gated flow
# (train --teacher) on the same pooled data, with slow movers' targets over ±4 frames,
# walkers ψ missed and balanced clusters: 1200 steps (checkpoints/tiny_distill.json,
# runs/tiny_distill/), then 2400 more (checkpoints/tiny_distill_more.json), then 2400
# more from a gentler lr of 3e-4 (checkpoints/tiny_polish.json, runs/tiny_polish/); the
# last checkpoint is exported (docs/experiments/2026-12-24-distillation.md).
# Validated every 200/400 steps on 3 default scenes. The AV2 pair of ../shared is the
# validation pair for moving objects and is never trained on (benchmarks/bench_real.py).
# About 15 minutes for stage 1 and 90 for stage 2 (three runs, each labelling and
# caching its pairs first) on 2 CPU cores; resumable.
KITTI_SEQ := ../shared/data/kitti/odometry/sequences/00
STREET_DATA := runs/learning/train_real_11500_32x8
REAL_KITTI := runs/real/train_kitti/kitti00_f00-19.h5
POOLED := $(TRAIN_DATA) $(STREET_DATA) $(dir $(REAL_KITTI))
checkpoint: $(STAMP)
	[ -f checkpoints/tiny_sim.pt ] || $(MAKE) checkpoint-sim
	$(BIN)/semanticflow simulate $(TRAIN_DATA) --scenes 64 --frames 8 --seed 11000
	$(BIN)/semanticflow simulate $(STREET_DATA) --scenes 32 --frames 8 --seed 11500 --street real
	$(BIN)/semanticflow simulate $(VAL_DATA) --scenes 3 --frames 8 --seed 12000
	mkdir -p $(dir $(REAL_KITTI))
	[ -f $(REAL_KITTI) ] || $(BIN)/semanticflow convert kitti $(KITTI_SEQ) $(REAL_KITTI) --frames 0:20
	if [ -f runs/tiny_street/summary.json ]; then :; else \
	  if [ -f runs/tiny_street/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --config checkpoints/tiny.json --data $(POOLED) \
	  --val $(VAL_DATA) --out runs/tiny_street $$R; fi
	$(BIN)/semanticflow export-checkpoint runs/tiny_street/last.pt checkpoints/tiny_teacher.pt
	if [ -f runs/tiny_distill/summary.json ]; then :; else \
	  if [ -f runs/tiny_distill/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --config checkpoints/tiny_distill.json --data $(POOLED) \
	  --val $(VAL_DATA) --out runs/tiny_distill $$R; fi
	if [ -f runs/tiny_distill_more/summary.json ]; then :; else \
	  if [ -f runs/tiny_distill_more/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --config checkpoints/tiny_distill_more.json --data $(POOLED) \
	  --val $(VAL_DATA) --out runs/tiny_distill_more $$R; fi
	if [ -f runs/tiny_polish/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --config checkpoints/tiny_polish.json --data $(POOLED) \
	  --val $(VAL_DATA) --out runs/tiny_polish $$R
	$(BIN)/semanticflow export-checkpoint runs/tiny_polish/last.pt checkpoints/tiny.pt

# The recipe of the shipped-model issue (docs/model.md, "The recipe"), into
# checkpoints/tiny_varied.pt: 80 varied scenes of 6 frames (family 11000; sensors
# vlp32/av2/kitti, traffic density, speeds and noise drawn per scene), pseudo-labelled,
# 3500 self-supervised steps validated every 250 on 4 varied scenes of family 12000, the
# best validation checkpoint exported (67 minutes of training on 2 CPU cores). It is
# better on simulated validation scenes and worse on the real AV2 and KITTI data than
# tiny.pt, so it is not the shipped model (checkpoints/README.md). Its config is the one
# stored in tiny_varied.pt (the stacked network, from before the tiny preset gained the
# cost volume), so this still reproduces that network.
VDATA := runs/v2
VTRAIN := $(VDATA)/train_11000_80x6v
VVAL := $(VDATA)/val_12000_4x6v
checkpoint-varied: $(STAMP)
	$(BIN)/semanticflow simulate $(VTRAIN) --scenes 80 --frames 6 --seed 11000 --vary
	$(BIN)/semanticflow simulate $(VVAL) --scenes 4 --frames 6 --seed 12000 --vary
	for f in $(VTRAIN)/scene_???.h5; do \
	  [ -f $${f%.h5}.labels.h5 ] || $(BIN)/semanticflow label $$f || exit 1; done
	if [ -f $(VDATA)/tiny/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --data $(VTRAIN) --val $(VVAL) \
	  --config checkpoints/tiny_varied.json --out $(VDATA)/tiny $$R
	$(BIN)/semanticflow export-checkpoint $(VDATA)/tiny/best.pt checkpoints/tiny_varied.pt

# Not shipped (docs/model.md, "Default and varied scenes pooled"): the shipped recipe on
# the 64 default and the 80 varied training scenes pooled, validated on 3 default and 4
# varied scenes, then selected on 48 default and 12 varied validation scenes, into
# runs/tiny_mix/selected.pt (about 75 minutes of training). Better on simulated test
# scenes than tiny.pt; it adds 0.1 m of flow to KITTI's static background.
MIX_SELECT := runs/learning/val_12100_12x8 runs/learning/val_12200_36x8 runs/v2/val_12100_12x6v
checkpoint-mix: $(STAMP)
	$(BIN)/semanticflow simulate $(TRAIN_DATA) --scenes 64 --frames 8 --seed 11000
	$(BIN)/semanticflow simulate $(VTRAIN) --scenes 80 --frames 6 --seed 11000 --vary
	$(BIN)/semanticflow simulate $(VAL_DATA) --scenes 3 --frames 8 --seed 12000
	$(BIN)/semanticflow simulate $(VVAL) --scenes 4 --frames 6 --seed 12000 --vary
	$(BIN)/semanticflow simulate runs/learning/val_12100_12x8 --scenes 12 --frames 8 --seed 12100
	$(BIN)/semanticflow simulate runs/learning/val_12200_36x8 --scenes 36 --frames 8 --seed 12200
	$(BIN)/semanticflow simulate runs/v2/val_12100_12x6v --scenes 12 --frames 6 --seed 12100 --vary
	$(BIN)/semanticflow label --jobs 2 $(TRAIN_DATA)/scene_???.h5 $(VTRAIN)/scene_???.h5
	if [ -f runs/tiny_mix/last.pt ]; then R=--resume; fi; \
	  $(BIN)/semanticflow train --data $(TRAIN_DATA) $(VTRAIN) --val $(VAL_DATA) $(VVAL) \
	  --preset tiny --steps 4500 --out runs/tiny_mix $$R
	$(BIN)/semanticflow select runs/tiny_mix --val $(MIX_SELECT) \
	  --out runs/tiny_mix/selected.pt --json runs/tiny_mix/select.json

# The paper's Table 3 (docs/eval.md, "Table 3"): the five loss rows (train --preset seflow,
# seflow+bf, ..., full), 3 training seeds each, 400 steps on the 64 training scenes of
# `make checkpoint`, two runs at a time; each run's last checkpoint scored on the 9 and 36
# default test pairs (family 13000), mean ± std per row (about 2 hours on 2 CPU cores).
TEST_DATA := runs/test/d_13000_3x8 runs/test/d_13100_12x8
table3: $(STAMP)
	$(BIN)/semanticflow simulate $(TRAIN_DATA) --scenes 64 --frames 8 --seed 11000
	$(BIN)/semanticflow simulate runs/test/d_13000_3x8 --scenes 3 --frames 8 --seed 13000
	$(BIN)/semanticflow simulate runs/test/d_13100_12x8 --scenes 12 --frames 8 --seed 13100
	$(BIN)/semanticflow label --jobs 2 $(TRAIN_DATA)/scene_???.h5
	$(BIN)/python scripts/table3.py --data $(TRAIN_DATA) --test $(TEST_DATA) \
	  --out runs/table3 --steps 400 --jobs 2

clean:
	rm -rf $(VENV) demo_out .pytest_cache mutants
