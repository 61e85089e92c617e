# fitsmc: every target creates .venv when missing and installs the package into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= results/paper
# numba's on-disk cache lives next to the sources; keep it out of git (see .gitignore)

.PHONY: help install reproduce test test-fast bench clean clean-cache

help:
	@echo "make reproduce  - set up and run the paper experiment (writes $(OUT))"
	@echo "make test       - set up with test extras and run the whole suite"
	@echo "make bench      - set up and run the benchmark"

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# the install ends by compiling every kernel into numba's cache (~30 s once), so no run,
# test or benchmark afterwards pays the JIT
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/fitsmc warmup --quiet
	@touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/fitsmc warmup --quiet
	@touch $@ $(VENV)/.installed

install: $(VENV)/.installed

reproduce: $(VENV)/.installed
	$(BIN)/fitsmc reproduce --out $(OUT)

test: $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 -q

test-fast: $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 -q -m "not slow and not fuzz"

bench: $(VENV)/.installed
	$(BIN)/fitsmc bench --peers --montecarlo --markdown docs/benchmarks.md

# numba's cache only tracks each kernel's own file: after editing a kernel that others inline,
# drop the cache so nothing stale is loaded
clean-cache:
	find src -name "*.nbi" -delete -o -name "*.nbc" -delete

clean:
	rm -rf $(VENV) results .pytest_cache .hypothesis
	find src tests -name __pycache__ -type d -prune -exec rm -rf {} +
