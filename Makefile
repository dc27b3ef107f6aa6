# cocontour: the two commands a user needs are `make demo` and `make test`;
# both do their own set-up on a fresh machine.
#
#   make demo    plan the paper's case, bring up vcan, start both firmware
#                nodes, upload, reconstruct, write the report (out/demo/)
#   make test    every test: Python unit tests, C unit tests (plain and
#                ASan+UBSan, a short libFuzzer run), and the end-to-end tests
#                over a real vcan bus
#   make sim     both firmware nodes on vcan0 (see the README)
#   make bench   benchmarks (print figures; not part of make test)
#   make lint    ruff, mypy and clang-format checks (CI runs it before make test)
#
# Where this kernel has no CAN, the bus parts run inside a small QEMU guest
# (tools/vcan-run); elsewhere directly on the host.

SHELL := bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
OUT := out
# test-unit runs its tests on this many processes (pytest-xdist)
TEST_JOBS ?= 2

include firmware/firmware.mk

.PHONY: all venv demo test test-unit test-c test-e2e test-long test-under-load test-bench sim bench clean lint

all: venv firmware

# --- Python environment -------------------------------------------------------

$(VENV)/.stamp: requirements.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $@

venv: $(VENV)/.stamp

# Benchmark-only dependencies (TOPP-RA, the single-robot reference).
$(VENV)/.bench-stamp: bench/requirements.txt $(VENV)/.stamp
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r bench/requirements.txt
	touch $@

# Lint, type and format checks, with the pinned tools of requirements-dev.txt.
$(VENV)/.dev-stamp: requirements-dev.txt $(VENV)/.stamp
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	touch $@

lint: $(VENV)/.dev-stamp
	$(VENV)/bin/ruff check host tests bench
	$(VENV)/bin/mypy
	$(MAKE) --no-print-directory firmware-format-check FW_CLANG_FORMAT=$(VENV)/bin/clang-format

# --- Tests --------------------------------------------------------------------

test: test-c test-unit test-e2e test-bench

# The benchmarks at their smallest size, so that they cannot rot (figures only).
test-bench: $(VENV)/.bench-stamp firmware
	$(PY) -m bench --quick

test-c: firmware-test firmware-asan-test fuzz-smoke

# The bench's dependencies too: tests/test_topp.py checks our time-optimal
# profile against TOPP-RA.
test-unit: venv $(VENV)/.bench-stamp firmware
	$(PY) -m pytest -n $(TEST_JOBS) -m "not vcan" tests

# The end-to-end tests need a real SocketCAN bus: vcan-run gives one.
# Their plans are made here first: planning in the guest's emulated CPU costs minutes.
test-e2e: venv firmware firmware-asan
	$(PY) tests/e2e_plans.py $(OUT)/e2e-plans
	COCONTOUR_E2E_PLANS=$(CURDIR)/$(OUT)/e2e-plans \
	    tools/vcan-run --channels vcan0,vcan1 -- $(PY) -m pytest --durations=10 -m "vcan and not long" tests

# The vcan suite three times in a row beside two CPU hogs and a second guest
# (outside make test: about an hour here). Figures in the README.
test-under-load: venv firmware firmware-asan
	mkdir -p $(OUT)
	tools/test-under-load 3

# The long run of issue 4 (outside make test): a lockstep upload of
# COCONTOUR_LONG_CYCLES cycles (default 600000, 10 min of trajectory at 1 ms)
# with host and node memory sampled as it goes.
test-long: venv firmware
	tools/vcan-run --channels vcan0,vcan1 -- env COCONTOUR_LONG=1 $(PY) -m pytest -m long -s tests

# --- The main job ---------------------------------------------------------------

demo: venv firmware
	tools/demo

sim: venv firmware
	tools/sim

bench: $(VENV)/.bench-stamp firmware
	$(PY) -m bench

clean:
	rm -rf build $(OUT) .pytest_cache .hypothesis
