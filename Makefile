# Two commands for a fresh machine:  make demo   and   make test
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test bench install clean system-deps train-data train train-real rescorer evaluate ship fuzz diagram

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required (found %s)" % sys.version.split()[0])'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# The CPU build of torch first: a bare range would let pip pick a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# Debian packages some tests need: headless Chromium (renders the Meshcat playback) and strace
# (proves nothing is downloaded). Installed when missing and run as root; otherwise those tests skip.
SYSTEM_DEPS := chromium strace
system-deps:
	@missing=""; for p in $(SYSTEM_DEPS); do command -v $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing$$missing (Debian packages)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else echo "not installed:$$missing; the tests that need them will be skipped"; fi; fi

demo: $(STAMP)
	$(BIN)/pickplace run scenarios/demo.yaml --record $(OUT)/demo.html

# README's picture of the pick diagram, drawn from the code by Graphviz (Debian: apt-get install graphviz).
diagram: $(STAMP)
	$(BIN)/python -m pickplace.draw_diagram --out docs/pick_diagram.png

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m pickplace.bench
	$(BIN)/python -m pickplace.bench_planning
	$(BIN)/python -m grasping.bench
	$(BIN)/python -m grasping.bench_predict
	$(BIN)/python -m grasping.bench_service

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache

# Contact-GraspNet training pipeline (README: "Training Contact-GraspNet"); every step resumes.
GEN := $(BIN)/python -m grasping.data.generate
train-data: $(STAMP)
	$(GEN) annotate --split train --count 1200 --workers 2
	$(GEN) annotate --split heldout --count 150 --workers 2
	$(GEN) scenes --split heldout --objects 150 --count 40 --out .cache/grasping/datasets/heldout --workers 2
	$(GEN) scenes --split heldout --objects 150 --count 40 --seed 1 --out .cache/grasping/datasets/heldout_val --workers 2
	$(GEN) scenes --split train --objects 1200 --count 2000 --out .cache/grasping/datasets/train --workers 2

train: $(STAMP)
	$(BIN)/python -m grasping.train --config grasping/configs/cpu_small.yaml

# The long run towards real objects (TRAIN_REAL_CONFIG: the `clear` score-target run, real_mixed_clear, forked at
# its step 11700 at 8x its learning rate, real_mixed_lr; with view statistics none of the forks, this one
# included, is ahead of their common start on the held-out views: model card, fourth session),
# resumed from its folder under models/contact_graspnet/runs/ (a fresh run starts from
# real_mixed_clear/checkpoint_0011700.pt): the
# validation scenes and the first TRAIN_REAL_MIN scenes of each training set are made (or completed) first,
# each annotating the objects it uses; training then starts and picks up the rest of the scenes as the
# generator writes them. train_mixed_b: twice the objects and the robosuite meshes (models/training_meshes).
# TRAIN_REAL_CONFIG=grasping/configs/real_mixed_clear.yaml (or real_mixed_rank, _modes, _adds, real_mixed.yaml)
# continues another run instead.
TRAIN_REAL_CONFIG ?= grasping/configs/real_mixed_lr.yaml
TRAIN_REAL_SCENES ?= 2000
TRAIN_REAL_MIN ?= 40
MIXED := --layout mixed --annotate-missing
# The mixed held-out views: training's validation and the shipped network's score calibration.
HELDOUT_MIXED = $(GEN) scenes --split heldout --objects 150 --count 40 $(MIXED) --out .cache/grasping/datasets/heldout_mixed --workers 2
MIXED_A := --split train --objects 1200 $(MIXED) --out .cache/grasping/datasets/train_mixed
MIXED_B := --split train --objects 2400 --meshes --seed 1 $(MIXED) --out .cache/grasping/datasets/train_mixed_b
train-real: $(STAMP)
	mkdir -p .cache/grasping
	$(GEN) import-meshes models/training_meshes
	$(HELDOUT_MIXED)
	$(GEN) scenes $(MIXED_A) --count $(TRAIN_REAL_MIN) --workers 2
	$(GEN) scenes $(MIXED_B) --count $(TRAIN_REAL_MIN) --workers 2
	( $(GEN) scenes $(MIXED_A) --count $(TRAIN_REAL_SCENES); $(GEN) scenes $(MIXED_B) --count $(TRAIN_REAL_SCENES) ) \
	  > .cache/grasping/train_mixed_scenes.log 2>&1 & \
	  $(BIN)/python -m grasping.train --config $(TRAIN_REAL_CONFIG); wait

# The learned re-scorer (grasping.rescore) on the shipped network's grasps; needs train-data.
RESCORE := $(BIN)/python -m grasping.rescore_train
rescorer: $(STAMP)
	$(RESCORE) data --data .cache/grasping/datasets/train --scenes 600 --passes 2 --out .cache/grasping/rescore/train --workers 2
	$(RESCORE) data --data .cache/grasping/datasets/heldout_val --passes 8 --out .cache/grasping/rescore/val --workers 2
	$(RESCORE) train --data .cache/grasping/rescore/train --val .cache/grasping/rescore/val --out .cache/grasping/rescore/rescorer.pt

# The shipped network (8 passes, and its network-alone row) against the baseline and the ground truth.
evaluate: $(STAMP)
	$(BIN)/python -m grasping.evaluate --checkpoint models/contact_graspnet/contact_graspnet.pt \
	  --data .cache/grasping/datasets/heldout --scenes 40 --forward-passes 8 --network-alone --workers 2 \
	  --ground-truth --out out/eval

# The shipped network from a training checkpoint (SHIP_FROM; default: the one chosen on the tune split, model
# card): score thresholds calibrated on heldout_mixed with view statistics, then the inference settings it
# carries (local regions, 0.9-quantile widths); made in a temporary file, moved into place when complete.
SHIP_FROM ?= models/contact_graspnet/runs/real_mixed_clear/checkpoint_0011700.pt
SHIPPED := models/contact_graspnet/contact_graspnet.pt
ship: $(STAMP)
	$(HELDOUT_MIXED)
	cp $(SHIP_FROM) $(SHIPPED).part
	$(BIN)/python -m grasping.calibrate $(SHIPPED).part --norm-statistics view
	$(BIN)/python -m grasping.carry_settings $(SHIPPED).part --local-regions --width-quantile 0.9
	mv $(SHIPPED).part $(SHIPPED)
	[ ! -f .cache/grasping/rescore/rescorer.pt ] || cp .cache/grasping/rescore/rescorer.pt models/contact_graspnet/rescorer.pt

# Malformed scenario / experiment files and predict calls (tests/fuzzing.py): counts in out/fuzz.json.
fuzz: $(STAMP)
	$(BIN)/python tests/fuzzing.py --files 2600 --predict 2600 --json out/fuzz.json
