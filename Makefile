# Quick start: `make demo` and `make test` each set everything up on a fresh machine.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint browser clean gpu-pack data heldout weights paper-weights \
  appearance-data appearance-weights tables

# The datasets of the shipped weights (models/lrgn/MODEL_CARD.md): top-view crops of training
# trays (dataset seeds 3000 and 1000, the default 1.5 mm label regions) and of held-out trays
# (seed 2000, 4 mm label regions: DATA_SCENARIO), never used for training.
TRAIN_DATA := data/train-128-s3000-top data/train-128-top data/train-72-top data/train-50-top \
  data/train-32-top data/train-200-top
TEST_DATA := data/test-128-top-r40 data/test-72-top-r40 data/test-50-top-r40 \
  data/test-32-top-r40 data/test-200-top-r40
DATA_SCENARIO := models/lrgn/dataset.yaml
# Held-out trays of a seed no folder above and no choice of recipe used (4000), for the paper
# protocol: with the default 1.5 mm label regions and with 4 mm ones.
HELDOUT := data/heldout-128-top data/heldout-72-top data/heldout-50-top data/heldout-32-top \
  data/heldout-200-top
HELDOUT_R40 := $(HELDOUT:%=%-r40)
HELDOUT_TRAYS := 128:3 72:2 50:2 32:3 200:2
# More trays of the two smallest standards, of a further unused seed (4100): their seed-4000
# folders hold about 95 seedlings each, one standard error about 2 points at 97 %.
HELDOUT_SMALL := data/heldout-32-top-s4100 data/heldout-50-top-s4100
HELDOUT_SMALL_TRAYS := 32:9 50:6
# The training set the GPU job packs (tools/device_train.sh).
GPU_DATA ?= $(TRAIN_DATA)
# Where `make weights` trains and writes its weights (never models/lrgn/).
WEIGHTS_DIR ?= runs/weights

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/transplanter demo --out out/demo --force
	$(BIN)/transplanter simulate --verify depth --report out/demo/report.json --force

# The suite runs on TEST_WORKERS processes (pytest-xdist), one test file each at a time, so that
# module fixtures are built once; OpenMP threads wait passively (no spinning between workers).
TEST_WORKERS ?= 2

test: $(STAMP) browser
	$(BIN)/ruff check .
	OMP_WAIT_POLICY=PASSIVE $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# Headless Chromium (Debian's package) opens the Meshcat recording in the tests.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  command -v apt-get >/dev/null 2>&1 || { echo "make: chromium is missing and apt-get is not available"; exit 1; }; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

# Renders the folders of TRAIN_DATA and TEST_DATA (`transplanter dataset --view top`: the tray
# camera's colour and depth re-projected straight down, planning/ortho.py). Resumable: a
# complete tray is skipped.
data: $(STAMP)
	$(BIN)/transplanter dataset --out data/train-128-s3000-top --trays 60 --tray-type 128 --seed 3000 --view top
	$(BIN)/transplanter dataset --out data/train-128-top --trays 15 --tray-type 128 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-72-top --trays 6 --tray-type 72 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-50-top --trays 8 --tray-type 50 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-32-top --trays 10 --tray-type 32 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-200-top --trays 6 --tray-type 200 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/test-128-top-r40 --trays 3 --tray-type 128 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-72-top-r40 --trays 2 --tray-type 72 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-50-top-r40 --trays 2 --tray-type 50 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-32-top-r40 --trays 3 --tray-type 32 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-200-top-r40 --trays 2 --tray-type 200 --seed 2000 --scenario $(DATA_SCENARIO) --view top

# Renders HELDOUT and HELDOUT_R40 (the same trays and images, labels of both region radii), and
# HELDOUT_SMALL.
heldout: $(STAMP)
	@for tt in $(HELDOUT_TRAYS); do t=$${tt%%:*}; n=$${tt##*:}; \
	  $(BIN)/transplanter dataset --out data/heldout-$$t-top --trays $$n --tray-type $$t \
	    --seed 4000 --view top || exit 1; \
	  $(BIN)/transplanter dataset --out data/heldout-$$t-top-r40 --trays $$n --tray-type $$t \
	    --seed 4000 --scenario $(DATA_SCENARIO) --view top || exit 1; done
	@for tt in $(HELDOUT_SMALL_TRAYS); do t=$${tt%%:*}; n=$${tt##*:}; \
	  $(BIN)/transplanter dataset --out data/heldout-$$t-top-s4100 --trays $$n --tray-type $$t \
	    --seed 4100 --view top || exit 1; done

# LRGN rebuilt from the datasets, without ImageNet, in about 70 minutes of two CPU cores: the
# region target from scratch (2 epochs, lr annealed across the batches from 1e-3), then the
# graded quality target with the backbone fixed up to stride 8 (1 epoch), both with the shipped
# weights' sampling (shifted and empty crops weighed up, the small standards repeated) and
# validated every epoch, the best kept; then the compact weights, their evaluation.json and
# FACTS.md in WEIGHTS_DIR, and the held-out figures of seed 4000 (`transplanter evaluate`, both
# protocols). Resumable: run it again after an interruption and each stage continues from its
# checkpoint (`train --resume`).
SAMPLING := --batch-size 32 --shifted-repeat 3 --empty-repeat 2 --folder-repeat 1 1 3 4 6 2
train_stage = if [ -f $(1)/checkpoint.pt ]; then \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) --out $(1) --resume; else \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) --out $(1) $(2); fi

weights: data heldout
	$(call train_stage,$(WEIGHTS_DIR)/region,--epochs 2 --val-every 1 --lr 1e-3 \
	  --schedule cosine-batch $(SAMPLING))
	$(call train_stage,$(WEIGHTS_DIR)/quality,--init $(WEIGHTS_DIR)/region/weights.pt \
	  --target quality --freeze s8 --epochs 1 --val-every 1 --lr 3e-4 --schedule cosine-batch \
	  $(SAMPLING))
	$(BIN)/python -m transplanter.perception.model_card --run $(WEIGHTS_DIR)/quality \
	  --test $(TEST_DATA) --out $(WEIGHTS_DIR)
	$(BIN)/transplanter evaluate --weights $(WEIGHTS_DIR)/weights.pt --data $(HELDOUT) \
	  --protocol both

# LRGN on the paper's protocol (models/lrgn/MODEL_CARD.md): the shipped weights warm-started
# on the paper's labels of the same training folders (the backbone fixed up to stride 8, the
# best validated epoch kept), compacted with its facts sheet into PAPER_DIR/card (the file
# shipped as models/lrgn/paper/weights.pt), and scored on the held-out trays of both region
# radii under both protocols. Resumable.
PAPER_DIR ?= runs/paper
PAPER_EPOCHS ?= 2
paper-weights: data heldout
	@if [ -f $(PAPER_DIR)/checkpoint.pt ]; then \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) --out $(PAPER_DIR) --resume; else \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) --out $(PAPER_DIR) --labels paper \
	    --init models/lrgn/weights.pt --freeze s8 --epochs $(PAPER_EPOCHS) --val-every 1 --lr 3e-4 \
	    --schedule cosine-batch --batch-size 32 --empty-repeat 2 --folder-repeat 1 1 3 4 6 2; fi
	$(BIN)/python -m transplanter.perception.model_card --run $(PAPER_DIR) --test $(HELDOUT) \
	  --out $(PAPER_DIR)/card
	$(BIN)/transplanter evaluate --weights $(PAPER_DIR)/card/weights.pt --data $(HELDOUT_R40)

# The paper's Tables 3, 5 and 6 (`transplanter reproduce`): every arm trained from scratch on
# the paper's labels of TRAIN_DATA, packed once at the 128 px input (.pack/tables, the paper's
# label set only: the crops decoded once, not by every arm), for TABLE_MINUTES of its
# process's CPU time, LRGN once for the three tables, each scored on the held-out trays of
# seed 4000. Resumable arm by arm.
TABLES_DIR ?= runs/tables
TABLE_MINUTES ?= 15
tables: data heldout
	@test -f .pack/tables/pack.json || $(BIN)/python -m transplanter.perception.pack \
	  --data $(TRAIN_DATA) --out .pack/tables --input-size 128 --labels paper
	$(BIN)/transplanter reproduce --table 3 5 6 --data .pack/tables --test $(HELDOUT) \
	  --out $(TABLES_DIR) --minutes $(TABLE_MINUTES)

# LRGN with appearance randomisation: training trays of every standard drawn in colours of their
# own (`transplanter dataset --appearance random`, sim/appearance.py: black, white or grey
# plastic, substrate and leaf colours from each tray's seed; dataset seed 5000, used by no
# other folder) beside the nominal folders, the new ones weighed up to about 40 % of an epoch
# (the shipped weights' sampling otherwise), the quality target, each stage APPEARANCE_MINUTES
# of its CPU time at most: the shipped weights warm-started with the backbone fixed up to
# stride 8 (APPEARANCE_DIR/s8), then the whole network at a third of the learning rate
# (APPEARANCE_DIR/all), the colour features the fixed layers hold included; then the compact
# weights and facts sheet in APPEARANCE_DIR/card, their held-out figures and the photographs of
# other appearances (bench_photo), beside the shipped weights' in the same run. Resumable.
APPEARANCE_TRAYS := 128:8 72:3 50:3 32:4 200:3
APPEARANCE_DATA := data/train-128-app data/train-72-app data/train-50-app data/train-32-app \
  data/train-200-app
APPEARANCE_DIR ?= runs/appearance
APPEARANCE_MINUTES ?= 60
APPEARANCE_SAMPLING := --target quality --epochs 1 --minutes $(APPEARANCE_MINUTES) --clock cpu \
  --schedule cosine-batch --val-every 1 --batch-size 32 --shifted-repeat 3 --empty-repeat 2 \
  --folder-repeat 1 1 3 4 6 2 4 6 8 10 4
appearance_stage = if [ -f $(1)/checkpoint.pt ]; then \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) $(APPEARANCE_DATA) --out $(1) --resume; else \
	  $(BIN)/transplanter train --data $(TRAIN_DATA) $(APPEARANCE_DATA) --out $(1) \
	    $(APPEARANCE_SAMPLING) $(2); fi
appearance-data: $(STAMP)
	@for tt in $(APPEARANCE_TRAYS); do t=$${tt%%:*}; n=$${tt##*:}; \
	  $(BIN)/transplanter dataset --out data/train-$$t-app --trays $$n --tray-type $$t \
	    --seed 5000 --view top --appearance random || exit 1; done

appearance-weights: data heldout appearance-data
	$(call appearance_stage,$(APPEARANCE_DIR)/s8,--init models/lrgn/weights.pt --freeze s8 --lr 3e-4)
	$(call appearance_stage,$(APPEARANCE_DIR)/all,--init $(APPEARANCE_DIR)/s8/weights.pt --lr 1e-4)
	$(BIN)/python -m transplanter.perception.model_card --run $(APPEARANCE_DIR)/all \
	  --test $(TEST_DATA) --out $(APPEARANCE_DIR)/card
	$(BIN)/transplanter evaluate --weights $(APPEARANCE_DIR)/card/weights.pt --data $(HELDOUT_R40)
	$(BIN)/python benchmarks/bench_photo.py --weights $(APPEARANCE_DIR)/card/weights.pt
	$(BIN)/python benchmarks/bench_photo.py

# The GPU training job's luggage: the wheels the device lacks (.whl: shapely for the metric)
# and the packed training set (.pack/train: GPU_LABELS, the one label set the job trains on).
# The device takes a working tree of GPU_TRAVEL_MIB in all, the tracked files (the shipped
# weights among them) and the wheels included: the pack gets what they leave, and is refused in
# one line when it would hold more. tools/device_train.sh runs the job there.
GPU_LABELS ?= physical
GPU_TRAVEL_MIB ?= 64
gpu-pack: $(STAMP)
	rm -rf .pack/train
	$(BIN)/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
	  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
	  -d .whl shapely==2.2.0
	@room=$$({ git ls-files -z | xargs -0 cat; cat .whl/*.whl; } | wc -c | \
	  awk '{printf "%.2f", $(GPU_TRAVEL_MIB) - $$1 / 1048576}'); \
	echo "gpu-pack: $$room MiB left for the pack (the device's $(GPU_TRAVEL_MIB) MiB less the tracked files and the wheels)"; \
	$(BIN)/python -m transplanter.perception.pack --data $(GPU_DATA) --out .pack/train \
	  --input-size 128 --labels $(GPU_LABELS) --max-mib $$room

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) out
