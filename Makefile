# hopeplan: everything runs from the virtual environment in .venv, made on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: install demo test docker-test lint typecheck bench sweep serve clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

## The main job: both paper scenarios x three planners, a table and the result figure.
demo: $(STAMP)
	$(VENV)/bin/hopeplan compare --out results

## Lint, format check, type-check and the whole test suite (on up to four cores: the closed loops are
## CPU-bound).
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(PY) -m pytest -q -n auto --maxprocesses 4 --dist worksteal

## The service tests against the service's container (needs a running Docker engine; builds the
## images, on a base made from Debian's packages where the public one cannot be pulled).
docker-test:
	docker/test.sh

typecheck: $(STAMP)
	$(VENV)/bin/mypy

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/hadolint docker/Dockerfile

bench: $(STAMP)
	$(PY) -m benchmarks

## The larger randomized closed-loop sweep (safety properties over many scenarios).
sweep: $(STAMP)
	$(VENV)/bin/hopeplan sweep --runs 2000 --out results/sweep

serve: $(STAMP)
	$(VENV)/bin/hopeplan serve

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache .hypothesis
