# Everything a fresh machine needs: Python 3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck pytest bench clean sample-data wheel-check

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/agpipe run pipelines/demo.toml

test: $(STAMP)
	$(BIN)/ruff check agpipe tests benchmarks examples
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

# Build the wheel, install it in a fresh venv outside the checkout, run the commands there.
wheel-check: $(STAMP)
	PYTHON=$(PYTHON) .ci/wheel_check

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_search.py

sample-data: $(STAMP)
	$(BIN)/python sample_data/make_sample_data.py

clean:
	rm -rf $(VENV) demo_out
