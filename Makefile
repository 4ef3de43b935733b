# Two commands for a fresh clone:  `make demo`  and  `make test`.
PY := .venv/bin/python
export WANDB_MODE ?= offline

.PHONY: setup demo test test-slow lint bench clean

.venv/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

setup: .venv/.installed

## Short training run on built-in synthetic shapes with stitched validation (CPU, minutes).
demo: .venv/.installed
	$(PY) -m normalstitch.train

## The default test suite (what CI runs): everything but the slow marker.
test: .venv/.installed
	$(PY) -m pytest -m "not slow" -q

## Slow checks: real CLI multiruns, DDP on two CPU processes, kill-and-resume.
test-slow: .venv/.installed
	$(PY) -m pytest -m slow -q

lint: .venv/.installed
	$(PY) -m ruff check src tests benchmarks experiments

bench: .venv/.installed
	$(PY) benchmarks/inference_speed.py

clean:
	rm -rf outputs multirun lightning_logs wandb .pytest_cache
