# fitsmc: every target creates .venv when missing and installs the package into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= results/paper
# the versions behind the documented numbers (pinned from the venv that produced them); an empty
# CONSTRAINTS installs the newest versions the lower bounds in pyproject.toml allow
CONSTRAINTS ?= constraints.txt
PIN    := $(if $(CONSTRAINTS),-c $(CONSTRAINTS))
# numba's on-disk cache lives next to the sources; keep it out of git (see .gitignore)

.PHONY: help install reproduce test test-fast typecheck bench constraints clean clean-cache

help:
	@echo "make reproduce  - set up and run the paper experiment (writes $(OUT))"
	@echo "make test       - set up with test extras and run the whole suite"
	@echo "make bench      - set up with test extras (the peers: Pinocchio, MuJoCo) and run the benchmark"
	@echo "make typecheck  - mypy on the public API ([tool.mypy] in pyproject.toml)"
	@echo "make constraints - re-pin constraints.txt from the current venv"

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# the install ends by compiling every kernel into numba's cache (about 1-2 min once, on two cores: the loop and every
# block's step for 1-7 joints), so no run, test or benchmark afterwards pays the JIT
$(VENV)/.installed: pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/python -m pip install --quiet $(PIN) -e .
	$(BIN)/fitsmc warmup --quiet
	@touch $@

$(VENV)/.installed-test: pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/python -m pip install --quiet $(PIN) -e ".[test]"
	$(BIN)/fitsmc warmup --quiet
	@touch $@ $(VENV)/.installed

install: $(VENV)/.installed

reproduce: $(VENV)/.installed
	$(BIN)/fitsmc reproduce --out $(OUT)

test: $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 -q

test-fast: $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 -q -m "not slow and not fuzz"

typecheck: $(VENV)/.installed-test
	$(BIN)/python -m mypy --config-file pyproject.toml

# after a deliberate upgrade (and re-checking the golden numbers): pin what the venv now holds
constraints: $(VENV)/.installed-test
	{ sed -n '/^#/p' constraints.txt; $(BIN)/python -m pip list --format=freeze --exclude-editable \
	  | grep -v -i -E '^(fitsmc|pip|setuptools|wheel)=='; } > constraints.txt.new && mv constraints.txt.new constraints.txt

# the peers of `bench --peers` (Pinocchio, MuJoCo) come with the test extras: on .installed alone a
# fresh machine's bench listed both as skipped
bench: $(VENV)/.installed-test
	$(BIN)/fitsmc bench --peers --montecarlo --markdown docs/benchmarks.md

# numba's cache only tracks each kernel's own file: after editing a kernel that others inline,
# drop the cache so nothing stale is loaded
clean-cache:
	find src -name "*.nbi" -delete -o -name "*.nbc" -delete

clean:
	rm -rf $(VENV) results .pytest_cache .hypothesis
	find src tests -name __pycache__ -type d -prune -exec rm -rf {} +
