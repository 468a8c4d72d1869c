# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Each creates the virtual environment .venv (Python >= 3.11) on first use and installs the project
# into it, building the planner's compiled kernel.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml setup.py host/planning/_gridsearch.c firmware_sim/_hardware.c
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]' --config-settings editable_mode=compat
	touch $@

demo: $(STAMP)
	$(BIN)/armhost run --start 0,0 --goal 90,0 --method equal-time --compare linear --record demo.rrd

test: $(STAMP) lint
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info host/planning/*.so firmware_sim/*.so
