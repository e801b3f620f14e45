# Quick start: `make demo` and `make test` each set everything up on a fresh machine.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint browser clean gpu-pack data data-top

# The training set the GPU job packs (transplanter dataset folders; models/lrgn/MODEL_CARD.md).
GPU_DATA ?= data/train-128-top data/train-72-top data/train-50-top data/train-32-top
DATA_SCENARIO := models/lrgn/dataset.yaml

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

# The datasets of the shipped weights' recipe (models/lrgn/MODEL_CARD.md): training trays of
# dataset seed 1000 and held-out trays of seed 2000, four tray standards, 4 mm label regions
# (DATA_SCENARIO). Resumable.
data: $(STAMP)
	$(BIN)/transplanter dataset --out data/train-128-r40 --trays 15 --tray-type 128 --seed 1000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/train-72-r40 --trays 6 --tray-type 72 --seed 1000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/train-50-r40 --trays 8 --tray-type 50 --seed 1000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/train-32-r40 --trays 10 --tray-type 32 --seed 1000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/test-128-r40 --trays 3 --tray-type 128 --seed 2000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/test-72-r40 --trays 2 --tray-type 72 --seed 2000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/test-50-r40 --trays 2 --tray-type 50 --seed 2000 --scenario $(DATA_SCENARIO)
	$(BIN)/transplanter dataset --out data/test-32-r40 --trays 3 --tray-type 32 --seed 2000 --scenario $(DATA_SCENARIO)

# The same held-out trays as top-view crops (`transplanter dataset --view top`: the camera's
# colour and depth re-projected straight down, planning/ortho.py) and two of 200 cells, the
# training trays of the
# top-view weights (models/lrgn/MODEL_CARD.md): 60 of dataset seed 3000 (the study's `s3000-top`
# arm) and 60 of seed 4000; and the trays of `make data`'s training folders (dataset seed 1000,
# four standards, the default 1.5 mm label regions) in top view, for the small standards and
# the GPU job's pack. Resumable.
data-top: $(STAMP)
	$(BIN)/transplanter dataset --out data/train-128-s3000-top --trays 60 --tray-type 128 --seed 3000 --view top
	$(BIN)/transplanter dataset --out data/train-128-s4000-top --trays 60 --tray-type 128 --seed 4000 --view top
	$(BIN)/transplanter dataset --out data/train-72-top --trays 6 --tray-type 72 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-50-top --trays 8 --tray-type 50 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-32-top --trays 10 --tray-type 32 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-128-top --trays 15 --tray-type 128 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/train-200-top --trays 6 --tray-type 200 --seed 1000 --view top
	$(BIN)/transplanter dataset --out data/test-128-top-r40 --trays 3 --tray-type 128 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-72-top-r40 --trays 2 --tray-type 72 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-50-top-r40 --trays 2 --tray-type 50 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-32-top-r40 --trays 3 --tray-type 32 --seed 2000 --scenario $(DATA_SCENARIO) --view top
	$(BIN)/transplanter dataset --out data/test-200-top-r40 --trays 2 --tray-type 200 --seed 2000 --scenario $(DATA_SCENARIO) --view top

# The GPU training job's luggage: the packed training set (.pack/train, at most 60 MiB) and the
# wheels the device lacks (.whl: shapely for the metric). tools/device_train.sh runs it there.
gpu-pack: $(STAMP)
	rm -rf .pack/train
	$(BIN)/python -m transplanter.perception.pack --data $(GPU_DATA) --out .pack/train \
	  --input-size 350
	$(BIN)/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
	  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
	  -d .whl shapely==2.2.0

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) out
