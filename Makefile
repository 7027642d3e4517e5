# jaxwater: two commands do all the set-up on a fresh machine with Python 3.11+ and Mesa EGL.
#   make demo   create .venv, install the pinned set, run the main job (writes into out/)
#   make test   the same set-up, then lint (ruff) and the whole test suite
# Other targets: make lab (JupyterLab on the tutorials), make bench (benchmarks), make lock.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.jaxwater-installed
OUT    ?= out

.PHONY: demo test lint lab bench lock sysdeps clean

$(STAMP): requirements.lock pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "jaxwater needs Python >= 3.11, found " + sys.version' 
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/jaxwater demo --out $(OUT)

sysdeps:
	bash .ci/sysdeps.sh

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Two workers (pytest-xdist): the suite waits on subprocesses, browsers and windows much of
# the time, so two share the cores well (the whole suite: 13 min on 2 cores, measured).
TEST_WORKERS ?= 2
# Then the tests marked `stored` (they compare a result stored in the repository, computed on
# one machine, with a fresh run) again with XLA's CPU code for other processors: XLA compiles
# for the processor it runs on (vector width, fused multiply-add), so these runs exercise here
# the rounding another machine has (README, "Across machines"). x86-64 only (the ISA names
# are x86's); STORED_ISAS= skips them.
STORED_ISAS ?= $(if $(filter x86_64,$(shell uname -m)),AVX2 SSE4_2)
test: $(STAMP) sysdeps lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS)
	@for isa in $(STORED_ISAS); do \
	  echo "make test: the stored-result tests again with XLA_FLAGS=--xla_cpu_max_isa=$$isa"; \
	  XLA_FLAGS="$${XLA_FLAGS:-} --xla_cpu_max_isa=$$isa" \
	    $(BIN)/python -m pytest -n $(TEST_WORKERS) -m stored || exit 1; \
	done

lab: $(STAMP)
	$(BIN)/jupyter lab tutorials $(if $(filter 0,$(shell id -u)),--allow-root)

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# Re-pin after changing dependencies in pyproject.toml (run inside a fresh venv).
lock: $(STAMP)
	$(BIN)/python -m pip freeze --exclude-editable > requirements.lock

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache
