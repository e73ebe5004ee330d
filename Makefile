# Two entry points (see README): `make demo` and `make test`. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

$(BIN)/activate: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[dev]"
	touch $(BIN)/activate

setup: $(BIN)/activate

demo: setup
	SDL_VIDEODRIVER=offscreen $(BIN)/python train_cli.py demo

test: setup
	SDL_VIDEODRIVER=offscreen $(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .

.PHONY: setup demo test lint
