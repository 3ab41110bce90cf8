# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean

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

test: lint
	$(BIN)/python -m pytest $(PYTEST_ARGS)

BENCH_STAMP := $(VENV)/.bench-installed

# The bench extra (Mitsuba 3 for the illumination ground truth), then pupil-detectors (the eye
# benchmark's peer), which declares opencv-python, which must never be installed: take it
# without dependencies; it runs on opencv-python-headless's cv2.
$(BENCH_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	$(BIN)/pip install --quiet --no-deps 'pupil-detectors==2.0.2' 'cysignals>=1.11'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/fieldsense bench all $(ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
