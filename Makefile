# formationkit — everything builds from nothing: `make test` creates the venv it needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test demo bench clean chromium

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,rotorpy]'
	touch $(STAMP)

# Browser tests drive Debian's Chromium; install it where this machine allows (root with apt).
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	  && apt-get install -y -q chromium >/dev/null; } || echo "chromium not installed: browser tests will skip"


install: $(STAMP)

test: $(STAMP) chromium
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/formationkit run demo -o out/demo --overwrite
	$(VENV)/bin/formationkit animate out/demo --overwrite
	$(VENV)/bin/formationkit view out/demo --overwrite
	$(VENV)/bin/formationkit report out/demo --overwrite
	$(PY) -m formationkit.viz.browser out/demo/viewer.html out/demo/viewer.png --time 25 --select 2 \
	  || echo "out/demo/viewer.png not written (the screenshot needs Chromium and Playwright)"

bench: $(STAMP)
	$(VENV)/bin/formationkit bench

clean:
	rm -rf $(VENV) out build src/*.egg-info .pytest_cache .hypothesis
