# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Each creates the virtual environment .venv (Python >= 3.11) on first use and installs the project
# into it, building the two compiled kernels (planner search, rig hardware) when a C compiler is there:
# `make demo` what running it needs (no extra: the demo plans, runs and records), `make test` the
# test extras too (pytest, ruff, mypy, the reference libraries, and the atlas extra: dask and pyarrow,
# which the test extra names as armsim[atlas]).
#
# The install is editable in setuptools' compat mode: a static .pth entry for the source tree, where
# the default mode's import finder made every start-up of the programs 25 ms longer. setuptools warns
# on each such install that the mode is transitional, in a 14-line banner; that one warning is
# filtered, by its message.
#
# `make test-pure` (run by CI after `make test`) installs the project as a user would, not editable,
# with ARMSIM_NO_EXTENSIONS=1 (the pure-Python kernels, as where no compiler is found), into a fresh
# $(PURE_VENV), and runs the planner, protocol, firmware and packaging tests on that installed copy.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
TEST_STAMP := $(VENV)/.installed-test-stamp
SOURCES := pyproject.toml setup.py host/planning/_gridsearch.c firmware_sim/_hardware.c \
	$(wildcard firmware_sim/firmware/c/*.c firmware_sim/firmware/c/*.h)
INSTALL := PYTHONWARNINGS='ignore:Compat editable installs' $(BIN)/python -m pip install --quiet \
	--config-settings editable_mode=compat

PURE_VENV ?= .venv-pure
PURE_TESTS := test_planning test_grid test_powermap \
	test_can_mapping test_crc test_framing test_messages test_robot test_session \
	test_transport test_fixedpoint test_controller test_motor test_plant test_rig test_packaging

.PHONY: demo test test-pure lint bench image clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(SOURCES) | $(BIN)/python
	$(INSTALL) -e .
	touch $@

# the same editable install with the test extras: it has everything the demo needs too
$(TEST_STAMP): $(SOURCES) | $(BIN)/python
	$(INSTALL) -e '.[test]'
	touch $@ $(STAMP)

demo: $(STAMP)
	$(BIN)/armhost run --start 0,0 --goal 90,0 --compare paper --compare linear --deadline 1.21 --record demo.rrd

test: $(TEST_STAMP) lint
	$(BIN)/python -m pytest --durations=15

lint: $(TEST_STAMP)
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

bench: $(TEST_STAMP)  # scikit-image, the planner's anchor, is a test extra
	$(BIN)/python bench/run_all.py

# `make image`: the firmware's Cortex-M4 image for QEMU's mps2-an386 (Cortex-M4F, 25 MHz; issue 17),
# $(IMAGE): the C firmware in $(FW_C) (its CPython bindings, py_*.c, left out) on the board support
# in $(BOARD), then its flash and RAM use. Every function of the firmware is linked in, also those
# the board's main does not call yet (no --gc-sections): the sizes are the whole firmware's.
# `make image IMAGE_DIR=dir IMAGE_DEFINES=-DNAME=value` builds a variant elsewhere
# (-DBOARD_EXIT_AFTER_TICKS=N: it ends after N ticks through semihosting).
#
# The toolchain is Debian's gcc-arm-none-eabi (12.2; .ci/run installs it), chosen over zig's clang
# (PyPI `ziglang` 0.17, -target thumb-freestanding-eabihf -mcpu=cortex_m4), both built at -O2 from
# the same sources and both bit for bit the Python model (bench/bench_isr_cycles.py):
# - the control ISR (when the two were compared): gcc's ran in 2,692 instructions at worst (3,296-4,114 cycles), zig's in 3,543
#   (4,225-5,288), 28% more;
# - flash: 19.5 kB (gcc) against 18.3 kB (zig), 6% less for zig;
# - a clean build: 1.7 s (gcc) against 10.9 s for zig's first (compiler_rt into its cache);
# - gcc's package brings binutils, whose objdump, nm and size this target and tests/test_image.py
#   read; the ziglang wheel is a 100 MB download (410 MB unpacked) with no disassembler;
# - zig installs without root, which does not matter where CI is root.
# -nostdlib with -lgcc: no C library, only the compiler's runtime (64-bit division). The FPU is
# there (hard-float ABI, fpv4-sp-d16) and the firmware uses none of it: -mgeneral-regs-only, since
# gcc otherwise moves 64-bit integers through d-registers (vldr/vstr d7 in fw_reference_init), which
# fault with the FPU left off; the start-up leaves it off, and tests/test_image.py finds no FPU
# instruction in the disassembly.
ARM_CC   ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
FW_C     := firmware_sim/firmware/c
BOARD    := $(FW_C)/board/mps2_an386
IMAGE_DIR ?= build/mps2_an386
IMAGE    := $(IMAGE_DIR)/firmware.elf
IMAGE_DEFINES ?=
IMAGE_SOURCES := $(filter-out $(FW_C)/py_%.c,$(wildcard $(FW_C)/*.c)) $(wildcard $(BOARD)/*.c)
IMAGE_OBJECTS := $(IMAGE_SOURCES:%.c=$(IMAGE_DIR)/%.o)
IMAGE_ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
IMAGE_CFLAGS := -std=c99 -O2 -g -Wall -Wextra $(IMAGE_ARCH) -mgeneral-regs-only -ffreestanding -fno-common \
	-fno-unwind-tables -fno-asynchronous-unwind-tables \
	-fstack-usage -MMD -MP -I$(FW_C) -I$(BOARD) $(IMAGE_DEFINES)
IMAGE_LDFLAGS := $(IMAGE_ARCH) -nostdlib -T $(BOARD)/mps2_an386.ld -Wl,-Map=$(IMAGE_DIR)/firmware.map

image: $(IMAGE)
	@$(ARM_SIZE) -A $(IMAGE) | awk '$$1 == ".text" { t = $$2 } $$1 == ".rodata" { r = $$2 } \
	$$1 == ".data" { d = $$2 } $$1 == ".bss" { b = $$2 } $$1 == ".stack" { s = $$2 } END { printf \
	"%s: flash %d B (code %d, constants %d, data %d), RAM %d B (data %d, bss %d, stack %d)\n", \
	"$(IMAGE)", t + r + d, t, r, d, d + b + s, d, b, s }'

$(IMAGE): $(IMAGE_OBJECTS) $(BOARD)/mps2_an386.ld
	$(ARM_CC) $(IMAGE_LDFLAGS) -o $@ $(IMAGE_OBJECTS) -lgcc

$(IMAGE_DIR)/%.o: %.c
	@command -v $(ARM_CC) >/dev/null || { echo "error: $(ARM_CC) not found: install the Debian \
	package gcc-arm-none-eabi (apt-get install gcc-arm-none-eabi)" >&2; exit 1; }
	@mkdir -p $(dir $@)
	$(ARM_CC) $(IMAGE_CFLAGS) -c -o $@ $<

-include $(IMAGE_OBJECTS:.o=.d)

clean:
	rm -rf $(VENV) $(PURE_VENV) build *.egg-info host/planning/*.so firmware_sim/*.so
