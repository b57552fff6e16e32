# formationkit — everything builds from nothing: `make test` creates the venv it needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test demo bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/formationkit run demo -o out/demo
	$(VENV)/bin/formationkit animate out/demo

bench: $(STAMP)
	$(VENV)/bin/formationkit bench

clean:
	rm -rf $(VENV) out build src/*.egg-info .pytest_cache .hypothesis
