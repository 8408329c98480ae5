# The two commands of the README: `make demo` (the main job) and `make test`.
# Both create ./.venv with everything the rig needs on first use. The rig always runs from this
# checkout (python -m from the repository root; services get PYTHONPATH), so the install is
# there for the dependencies: a plain one, because setuptools' editable mode warns on every build.
# npm brings the web client's three.js and iwer (served from node_modules, no bundler) and the
# test client of the Foxglove view. The browser tests need Debian's chromium: installed here when
# the machine lets us (root with apt-get); elsewhere those tests skip and say why.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test venv browser clean

$(STAMP): pyproject.toml package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet '.[test]'
	npm ci --no-audit --no-fund --loglevel=error
	touch $(STAMP)

venv: $(STAMP)

# Never `playwright install`: it downloads a browser build; the tests drive Debian's chromium.
browser:
	@if [ ! -x /usr/bin/chromium ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		(apt-get update -qq && apt-get install -y -qq chromium) >/dev/null; fi

demo: $(STAMP)
	$(PY) -m rig demo

test: $(STAMP) browser
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) node_modules .pytest_cache .hypothesis build
