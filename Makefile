# torchrl_oscar: two commands on a fresh machine, `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
TORCH_PIN := torch==2.13.0
# Episodes of `make run`: as many as finish in under 30 minutes on a 2-core machine (see README).
RUN_EPISODES ?= 10
# Test processes (pytest-xdist; tests sharing an expensive module fixture carry one
# xdist_group, which --dist loadgroup keeps on one worker); 0 runs the suite in this process.
TEST_WORKERS ?= 2

.PHONY: venv run example test test-fast test-slow bench lint format clean

venv: $(STAMP)

# torch is pinned and installed first: an unpinned torch pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_PIN)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: venv
	$(VENV)/bin/oscar-train episodes=$(RUN_EPISODES)

example: venv
	$(PY) examples/compose_modules.py

test: venv
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --durations=15

# The unit tier: `make test` without the tests marked integration (they train, start processes
# or build a wheel); the tiers are declared in pyproject.toml.
test-fast: venv
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --durations=15 -m "not slow and not integration"

test-slow: venv
	$(PY) -m pytest -q -m slow

bench: venv
	$(PY) benchmarks/run_all.py

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
