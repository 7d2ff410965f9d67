# tiremu: the two commands a fresh machine needs are `make demo` and `make test`.
# One virtual environment, two stamps: `make demo` installs tiremu with only what the demo
# needs (the runtime and the `plot` extra); `make test` and the others add the `dev` extras.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_STAMP := $(VENV)/.installed-demo

.PHONY: demo test test-random lint bench bench-quick clean test-socketcan test-systemd vm-shell fuzz envelope

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(DEMO_STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[plot]"
	touch $(DEMO_STAMP)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(DEMO_STAMP)
	$(BIN)/tiremu demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	TIREMU_REQUIRE_TMPFS=1 $(BIN)/pytest -m "not socketcan" --hypothesis-profile=ci
	$(MAKE) --no-print-directory test-socketcan
	$(MAKE) --no-print-directory test-systemd

# random exploration of the hypothesis tests (new examples each run; failures print a seed
# and a blob to reproduce: add them to the test as @example)
test-random: $(STAMP)
	$(BIN)/pytest -m "not socketcan" --hypothesis-profile=random $(PYTEST_ARGS)

# Real SocketCAN (vcan, can-utils): the `socketcan` tests in one pytest process, on this host
# where it has vcan, else in a QEMU/TCG VM (tests/vm/vm.py; .ci/run installs what it needs),
# else skipped with one line saying why.
test-socketcan: $(STAMP)
	$(BIN)/python tests/vm/vm.py suite

# The service under systemd as PID 1 in the VM, installed as systemd/README.md says, on two
# kvaser_pci CAN controllers (tests/vm/test_systemd_guest.py); prints what it checked.
test-systemd: $(STAMP)
	$(BIN)/python tests/vm/vm.py systemd

# make vm-shell CMD="candump -n 3 vcan0 & cangen -n 3 vcan0; wait": a command in the VM
vm-shell: $(STAMP)
	$(BIN)/python tests/vm/vm.py shell

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# every benchmark in bench/, each in its own process; rewrites BENCHMARKS.md (< 15 min)
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python bench/run_all.py

# CI smoke run: each benchmark briefly; asserts they ran and the compared tools agree
bench-quick: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python bench/run_all.py --quick

# make fuzz [FUZZ_N=200] [FUZZ_SEED=N]: damaged logs of every format through decode, estimate,
# replay and recover, each case classified (docs/fuzzing.md); the seed is printed
fuzz: $(STAMP)
	FUZZ_N="$(FUZZ_N)" FUZZ_SEED="$(FUZZ_SEED)" $(BIN)/python -m tests.fuzz

# the operating envelope (docs/envelope.md): heat maps, report.md and summary.json in envelope/
envelope: $(STAMP)
	$(BIN)/tiremu sim envelope -o envelope $(ENVELOPE_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
