# One image for every service of the rig; the compose file picks the module to run
# (`sc-service NAME` = python -m services.NAME with the SC_* settings, see deploy/sc-service).
#
# BASE_IMAGE: any Debian-like image with Python 3.11 and its venv module. The default is the
# public one; where no registry is reachable, deploy/build-images.sh builds a local base from
# Debian's packages (debootstrap) and passes it here.
# Dependencies (pyproject's, and the gamepad extra's for the input service's pad sources) come
# from deploy/wheels/ with --no-index when that folder holds wheels (the script fills it on the
# host), else from the package index (gcc is then installed in the build stage only, for evdev's
# sdist). The final stage has the virtualenv and the sources only.
ARG BASE_IMAGE=python:3.11-slim
# ROS_PACKAGES: Debian packages the final stage needs besides (the ROS bridge's rospy and messages:
# docker-compose.ros.yml). Installed only when the base lacks them; deploy/build-images.sh --ros
# builds a base that has them, so its build needs no network.
ARG ROS_PACKAGES=""

FROM ${BASE_IMAGE} AS deps
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PIP_ROOT_USER_ACTION=ignore
COPY deploy/wheels/ /wheels/
COPY pyproject.toml /tmp/pyproject.toml
RUN set -eu; \
    python3 -c 'import tomllib; p = tomllib.load(open("/tmp/pyproject.toml", "rb"))["project"]; print("\n".join(p["dependencies"] + p["optional-dependencies"]["gamepad"]))' \
        > /tmp/requirements.txt; \
    python3 -m venv /opt/venv; \
    if ls /wheels/*.whl >/dev/null 2>&1; then \
        /opt/venv/bin/pip install --no-index --find-links /wheels -r /tmp/requirements.txt; \
    else \
        if ! command -v gcc >/dev/null; then \
            apt-get update -qq && apt-get install -y -qq --no-install-recommends gcc libc6-dev linux-libc-dev >/dev/null; \
        fi; \
        /opt/venv/bin/pip install -r /tmp/requirements.txt; \
    fi; \
    /opt/venv/bin/pip uninstall -y -q pip; \
    rm -rf /root/.cache
COPY deploy/trim-venv.py /tmp/trim-venv.py
RUN python3 /tmp/trim-venv.py /opt/venv

FROM ${BASE_IMAGE}
ARG ROS_PACKAGES
RUN missing=""; for p in $ROS_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done; \
    if [ -n "$missing" ]; then \
        apt-get update -qq && apt-get install -y -qq --no-install-recommends $missing >/dev/null \
        && rm -rf /var/lib/apt/lists/*; \
    fi
# pinocchio's wheels link the system's OpenMP and quadmath runtimes (the local base has them).
RUN if ! ldconfig -p | grep -q 'libgomp.so.1 ' || ! ldconfig -p | grep -q 'libquadmath.so.0 '; then \
        apt-get update -qq && apt-get install -y -qq --no-install-recommends libgomp1 libquadmath0 >/dev/null \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
 && groupadd --system --gid 10001 rig \
 && useradd --system --uid 10001 --gid rig --home-dir /home/rig --create-home --shell /usr/sbin/nologin rig \
 && mkdir -p /data && chown rig:rig /data
COPY --from=deps /opt/venv /opt/venv
WORKDIR /app
# The web client's three.js and iwer, served by the viz bridge (npm ci on the host: make venv).
COPY node_modules/three/package.json node_modules/three/
COPY node_modules/three/build node_modules/three/build
COPY node_modules/three/examples/jsm node_modules/three/examples/jsm
COPY node_modules/iwer node_modules/iwer
COPY deploy/sc-service /usr/local/bin/sc-service
COPY pyproject.toml ./
COPY common common
COPY services services
COPY rig rig
COPY analysis analysis
RUN /opt/venv/bin/python -m compileall -q common services rig analysis
# The services run from /app (as `make demo` runs them from the checkout). Connection and
# rig settings come from the SC_* environment variables (common/session.py, deploy/sc-service).
ENV PATH=/opt/venv/bin:$PATH PYTHONPATH=/app PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    HOME=/home/rig MPLCONFIGDIR=/tmp/matplotlib
USER rig
STOPSIGNAL SIGTERM
CMD ["python", "-m", "rig", "--help"]
