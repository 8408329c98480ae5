# The two commands of the README: `make demo` (the main job) and `make test`.
# Both create ./.venv with everything the rig needs on first use. The rig always runs from this
# checkout (python -m from the repository root; services get PYTHONPATH), so the install is
# there for the dependencies: a plain one, because setuptools' editable mode warns on every build.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet '.[test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m rig demo

test: $(STAMP)
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
