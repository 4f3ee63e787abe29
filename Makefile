# Everything a fresh machine needs: Python 3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Every dependency, dev tools and build backend included, pinned with hashes (uv pip compile).
LOCK := requirements/lock.txt
LOCK_TARGET := --python-version 3.11 --python-platform x86_64-unknown-linux-gnu

.PHONY: demo test lint typecheck pytest bench clean sample-data wheel-check lock test-latest

$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

# Refresh the lock from pyproject.toml's ranges (newest versions that satisfy them). Run
# `make test-latest` first: it tries the suite on those versions in a separate venv.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml requirements/build.in --extra dev --generate-hashes \
	    $(LOCK_TARGET) --upgrade --quiet -o $(LOCK)

# By hand, before `make lock`: the whole suite on today's newest versions, in .venv-latest.
test-latest:
	rm -rf .venv-latest
	$(PYTHON) -m venv .venv-latest || python3 -m venv .venv-latest
	.venv-latest/bin/python -m pip install --quiet -e '.[dev]'
	.venv-latest/bin/ruff check agpipe tests benchmarks examples _agpipe_entry.py
	.venv-latest/bin/mypy
	.venv-latest/bin/python -m pytest -q

demo: $(STAMP)
	$(BIN)/agpipe run pipelines/demo.toml

test: $(STAMP)
	$(BIN)/ruff check agpipe tests benchmarks examples _agpipe_entry.py
	$(BIN)/mypy
	.ci/pytest_halves

# The suite in one process (about twice the wall time of `make test`'s two halves).
pytest: $(STAMP)
	$(BIN)/python -m pytest -q

# Build the wheel, install it in a fresh venv outside the checkout, run the commands there.
wheel-check: $(STAMP)
	PYTHON=$(PYTHON) .ci/wheel_check

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_search.py

sample-data: $(STAMP)
	$(BIN)/python sample_data/make_sample_data.py

clean:
	rm -rf $(VENV) .venv-latest demo_out
