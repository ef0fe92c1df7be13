# Two entry points for a fresh machine: `make demo` and `make test`.
# Each creates .venv on first use and installs the project with what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch is pinned in the same pip call as everything else: a bare `torch`
# requirement would otherwise pull a multi-GB CUDA build.
TORCH := torch==2.13.0
# pytest-xdist workers for `make test`, one per core of the 2-core machine the suite's
# 15-minute bound is set for; `make test WORKERS=0` runs it in one process.
WORKERS ?= 2

.PHONY: demo test lint clean

$(BIN)/navstack: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH)" -e ".[dev]"
	$(BIN)/pip install -q --no-deps "MAVProxy==1.8.75"
	touch $@

demo: $(BIN)/navstack
	$(BIN)/navstack demo

test: $(BIN)/navstack
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest -n $(WORKERS) --dist loadfile

lint: $(BIN)/navstack
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info
