# Everything a fresh machine with python3 needs: a venv in .venv with the package and its test tools.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

.PHONY: setup run test lint clean
setup: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/nasrem run configs/puma.yaml

lint: $(STAMP)
	$(VENV)/bin/ruff check nasrem tests scripts
	$(VENV)/bin/ruff format --check nasrem tests scripts
	$(VENV)/bin/mypy

test: lint
	$(VENV)/bin/python -m pytest -q

clean:
	-$(VENV)/bin/nasrem clean
