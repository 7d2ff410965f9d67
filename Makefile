# tiremu: the two commands a fresh machine needs are `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-random lint bench bench-quick clean test-socketcan vm-shell fuzz envelope

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tiremu demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest -m "not socketcan" --hypothesis-profile=ci
	$(MAKE) --no-print-directory test-socketcan

# random exploration of the hypothesis tests (new examples each run; failures print a seed
# and a blob to reproduce: add them to the test as @example)
test-random: $(STAMP)
	$(BIN)/pytest -m "not socketcan" --hypothesis-profile=random $(PYTEST_ARGS)

# Real SocketCAN (vcan, can-utils): the `socketcan` tests in one pytest process, on this host
# where it has vcan, else in a QEMU/TCG VM (tests/vm/vm.py; .ci/run installs what it needs),
# else skipped with one line saying why.
test-socketcan: $(STAMP)
	$(BIN)/python tests/vm/vm.py suite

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
