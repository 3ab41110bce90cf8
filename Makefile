# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint typecheck bench clean gesture-model shapes-model system-tools readme

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/fieldsense run $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check appliance drivers simulator firmware_bridge tests

# mypy over the runtime packages (pyproject's [tool.mypy] says which and why)
typecheck: $(STAMP)
	$(BIN)/mypy

# The system tools the tests run (deploy/system-tools.txt): installed when this is root with apt,
# else the tests that need them are skipped with a line saying what to install.
system-tools:
	@deploy/install-system-tools

test: lint typecheck system-tools
	$(BIN)/python -m pytest $(PYTEST_ARGS)

BENCH_STAMP := $(VENV)/.bench-installed

# The bench extra (Mitsuba 3 for the illumination ground truth, sktime's MiniRocket), then pupil-detectors (the eye
# benchmark's peer), which declares opencv-python, which must never be installed: take it
# without dependencies; it runs on opencv-python-headless's cv2.
$(BENCH_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	$(BIN)/pip install --quiet --no-deps 'pupil-detectors==2.0.2' 'cysignals>=1.11'
	touch $(BENCH_STAMP)

# The real datasets are found by argument only (an installed appliance has no source tree).
DATASETS ?= ../shared/datasets

bench: $(BENCH_STAMP)
	$(BIN)/fieldsense bench all --datasets $(DATASETS) $(ARGS)

# The gesture estimator's built-in model: simulated trials, trained by the offline command
# (tests/appliance/estimators/gesture/test_builtin_model.py checks the shipped file is what this writes).
GESTURE_MODEL := appliance/estimators/gesture/data/builtin_model.json
gesture-model: $(STAMP)
	rm -rf build/gesture-sim
	$(BIN)/fieldsense simulate gestures --persons 3 --reps 5 --seed 0 --out build/gesture-sim
	$(BIN)/fieldsense gesture train build/gesture-sim --out $(GESTURE_MODEL)

# The objects tracker's built-in silhouette classes (person, vehicle, cyclist, other): simulated
# silhouettes, trained by the offline command (tests/appliance/estimators/objects/shapes/
# test_builtin_model.py checks the shipped file holds what this writes).
SHAPES_MODEL := appliance/estimators/objects/shapes/data/builtin_model.npz
shapes-model: $(STAMP)
	rm -rf build/silhouette-sim
	$(BIN)/fieldsense simulate silhouettes --per-class 40 --seed 0 --out build/silhouette-sim
	$(BIN)/fieldsense shapes train build/silhouette-sim --out $(SHAPES_MODEL)

# The README's bench list and config keys, generated from the bench and config tables
readme: $(STAMP)
	$(BIN)/python -m appliance.harness.readme

clean:
	rm -rf $(VENV) build *.egg-info
