# The two commands of the README. Each creates .venv on first use and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ruvifist-hil demo --out out/demo

# Bytecode written here too (see test-fast): the e2e tier starts ~100 processes of the project.
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest -q

# The sans-IO tier: no sockets, no processes, under 30 s. Bytecode is written even where the
# environment says not to (PYTHONDONTWRITEBYTECODE, set on the lab hosts): without the .pyc
# files every run compiles the project and pytest rewrites every test module again, ~2.5 s CPU.
# Two pytest-xdist workers, a test file to one worker (its module fixtures built once): ~6 s
# more CPU (each worker imports and collects the tier), ~7 s less wall on the 2 cores.
test-fast: $(STAMP)
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest -q -n 2 --dist loadfile tests/unit

bench: $(STAMP)
	$(BIN)/python tools/bench/run_all.py

clean:
	rm -rf $(VENV) out build *.egg-info
