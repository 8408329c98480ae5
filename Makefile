# The two commands of the README: `make demo` (the main job) and `make test`.
# Both create ./.venv with everything the rig needs on first use. The rig always runs from this
# checkout (python -m from the repository root; services get PYTHONPATH), so the install is
# there for the dependencies: a plain one, because setuptools' editable mode warns on every build.
# npm brings the web client's three.js and iwer (served from node_modules, no bundler) and the
# test client of the Foxglove view.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test venv system browser clean

$(STAMP): pyproject.toml package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	npm ci --no-audit --no-fund --loglevel=error  # first: the build copies the web client's three and iwer
	rm -rf build  # setuptools would pack the stale files of an earlier build's build/lib too
	$(PY) -m pip install --quiet '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# System packages some tests need, installed when the machine lets us (root with apt-get):
# Debian's chromium for the browser tests (never `playwright install`: it downloads a browser
# build), docker.io, docker-compose and debootstrap for the compose rig (tests/test_docker_rig.py
# builds its base image with debootstrap and caches it in ~/.cache/sc-rig-docker), iproute2 for
# the network-namespace test, and Debian's ROS 1 core (roscore, rospy, actionlib, genpy and the
# sensor/geometry/trajectory messages) for the ROS bridge's tests (tests/test_robot_ros.py). Elsewhere those
# tests skip and say why.
system:
	@missing=""; \
	[ -x /usr/bin/chromium ] || missing="$$missing chromium"; \
	command -v dockerd >/dev/null || missing="$$missing docker.io"; \
	command -v docker-compose >/dev/null || missing="$$missing docker-compose"; \
	command -v debootstrap >/dev/null || missing="$$missing debootstrap"; \
	command -v ss >/dev/null && command -v ip >/dev/null || missing="$$missing iproute2"; \
	command -v roscore >/dev/null || missing="$$missing ros-core"; \
	for pkg in rospy sensor_msgs geometry_msgs actionlib genpy trajectory_msgs; do \
		[ -d /usr/lib/python3/dist-packages/$$pkg ] || missing="$$missing python3-$$(echo $$pkg | tr _ -)"; done; \
	if [ -n "$$missing" ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		(apt-get update -qq && apt-get install -y -qq $$missing) >/dev/null; fi

browser: system

demo: $(STAMP)
	$(PY) -m rig demo

test: $(STAMP) system
	$(PY) -m pytest -q --durations=25

clean:
	rm -rf $(VENV) node_modules .pytest_cache .hypothesis build dist deploy/wheels/*.whl deploy/wheels/.key
