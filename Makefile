# Two commands on a fresh machine: `make train` and `make test`.
# Both create .venv/ at the repository root when it is missing.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
# Exact versions of every dependency; torch first, pinned, so that pip takes the CPU wheel
# instead of resolving a multi-GB CUDA build.
PIN    := -c constraints.txt

.PHONY: train test lint bench figures clean-venv

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(VENV)/.installed: $(PY) pyproject.toml constraints.txt
	$(PIP) install --quiet torch==2.13.0
	$(PIP) install --quiet $(PIN) -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) install --quiet $(PIN) -e '.[test]'
	touch $@

train: $(VENV)/.installed
	$(PY) -m bbrl.train env=sim tasks=all $(ARGS)

test: $(VENV)/.installed-test
	$(PY) -m ruff check bbrl robot tests
	$(PY) -m pytest -q $(ARGS)

lint: $(VENV)/.installed-test
	$(PY) -m ruff check bbrl robot tests
	$(PY) -m ruff format --check bbrl robot tests

bench: $(VENV)/.installed
	$(PY) -m bbrl.bench all

figures: $(VENV)/.installed
	$(PY) -m bbrl.plots benchmark --out outputs/reference/benchmark_tasks.png

clean-venv:
	rm -rf $(VENV)
