# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Each creates the virtual environment .venv (Python >= 3.11) on first use and installs the project
# into it, building the two compiled kernels (planner search, rig hardware) when a C compiler is there.
#
# `make test-pure` (run by CI after `make test`) installs the project as a user would, not editable,
# with ARMSIM_NO_EXTENSIONS=1 (the pure-Python kernels, as where no compiler is found), into a fresh
# $(PURE_VENV), and runs the planner, protocol, firmware and packaging tests on that installed copy.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

PURE_VENV ?= .venv-pure
PURE_TESTS := test_planning test_grid test_powermap \
	test_can_mapping test_crc test_framing test_messages test_robot test_session \
	test_transport test_fixedpoint test_controller test_motor test_plant test_rig test_packaging

.PHONY: demo test test-pure lint bench clean

$(STAMP): pyproject.toml setup.py host/planning/_gridsearch.c firmware_sim/_hardware.c
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]' --config-settings editable_mode=compat
	touch $@

demo: $(STAMP)
	$(BIN)/armhost run --start 0,0 --goal 90,0 --compare paper --compare linear --deadline 1.21 --record demo.rrd

test: $(STAMP) lint
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# From outside the source tree, so that the tests import the installed copy; the switch is off at run
# time, so the kernels in use are the ones that were installed.
test-pure:
	rm -rf $(PURE_VENV) build
	$(PYTHON) -m venv $(PURE_VENV)
	$(PURE_VENV)/bin/python -m pip install --quiet --upgrade pip
	ARMSIM_NO_EXTENSIONS=1 $(PURE_VENV)/bin/python -m pip install --quiet '.[test]'
	cd $(PURE_VENV) && env -u ARMSIM_NO_EXTENSIONS bin/python -c 'import firmware_sim.hardware as h, \
	host.planning as p; print("installed:", p.__file__); assert p.KERNEL == h.KERNEL == "python"'
	cd $(PURE_VENV) && env -u ARMSIM_NO_EXTENSIONS bin/python -m pytest -p no:cacheprovider \
	-c $(CURDIR)/pyproject.toml --rootdir $(CURDIR) $(PURE_TESTS:%=$(CURDIR)/tests/%.py)

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) $(PURE_VENV) build *.egg-info host/planning/*.so firmware_sim/*.so
