# Two entry points (README quick start): `make demo` and `make test`. Each sets itself up.
VENV   ?= .venv
PYTHON ?= python3
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-variant lint format setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# Exact pin: the CPU build from local disk. A range would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[train,dev,cluster]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/companion demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	$(BIN)/python -m pytest -q
	$(MAKE) test-variant

# The numerical tests again under other BLAS and SIMD kernels and 2 threads (.ci/numerics-variant).
test-variant: $(STAMP)
	PYTHON=$(BIN)/python .ci/numerics-variant

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
