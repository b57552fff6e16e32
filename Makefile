# formationkit — everything builds from nothing: `make test` creates the venv it needs.
# Development, tests and the demo install the exact versions of requirements/lock.txt; `make lock` renews it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
LOCK   := requirements/lock.txt

.PHONY: install test lint format lock demo bench clean chromium

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --requirement $(LOCK)
	$(PY) -m pip install --quiet --no-deps --editable .
	touch $(STAMP)

# Browser tests drive Debian's Chromium; install it where this machine allows (root with apt), reading the
# package lists first when a new machine has none yet.
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	  && { apt-get install -y -q chromium >/dev/null 2>&1 \
	       || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }; }; } \
	  || echo "chromium not installed: browser tests will skip"

install: $(STAMP)

test: $(STAMP) chromium
	$(PY) -m pytest

# Lint: ruff's checks and its formatter (configured in pyproject.toml), over the sources, tests and benchmarks.
lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

format: $(STAMP)
	$(VENV)/bin/ruff check --fix src tests benchmarks
	$(VENV)/bin/ruff format src tests benchmarks

# Renew the lock after changing a dependency in pyproject.toml, or to move to newer releases on purpose:
# then re-record the golden files (tests/golden/record.py) if, and only if, a golden test says the results moved.
lock: $(STAMP)
	$(VENV)/bin/uv pip compile pyproject.toml --extra dev --extra rotorpy --extra ros --extra envs --python-version 3.11 \
	  --python-platform linux --no-header --annotation-style line --output-file $(LOCK)

demo: $(STAMP)
	$(VENV)/bin/formationkit warmup demo
	$(VENV)/bin/formationkit run demo -o out/demo --overwrite --figures all
	$(VENV)/bin/formationkit animate out/demo --overwrite
	$(VENV)/bin/formationkit view out/demo --overwrite
	$(VENV)/bin/formationkit report out/demo --overwrite
	$(PY) -m formationkit.viz.browser out/demo/viewer.html out/demo/viewer.png --time 25 --select 2 \
	  || echo "out/demo/viewer.png not written (the screenshot needs Chromium and Playwright)"

bench: $(STAMP)
	$(VENV)/bin/formationkit bench

clean:
	rm -rf $(VENV) out build src/*.egg-info .pytest_cache .hypothesis
