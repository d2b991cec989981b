# The README's two commands: `make run` (set up, then fly the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run assess test lint bench setup

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

# The paper's engagement against the bundled SITL fleet, with the live dashboard
# (5x faster than real time: about 30 s). The threat assessment alone: `make assess`.
run: $(STAMP)
	$(BIN)/occupy run missions/paper_6_3.toml --speedup 5

assess: $(STAMP)
	$(BIN)/occupy assess missions/paper_6_3.toml

test: $(STAMP)
	bash tools/test.sh

# ruff, strict mypy, and the import-linter contracts of pyproject.toml (the layers).
lint: $(STAMP)
	$(BIN)/ruff check gcs_occupy sim_link tests tools
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

bench: $(STAMP)
	$(BIN)/python tools/bench_model.py
	$(BIN)/python tools/bench_sim.py
	$(BIN)/python tools/bench_loop.py --quick
