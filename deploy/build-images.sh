#!/usr/bin/env bash
# Build the rig's images where no image registry and no package index are reachable from a build:
#
#   1. the base image (SC_BASE_IMAGE, default sc-rig-base:bookworm): Debian bookworm with Python
#      3.11 from debootstrap, imported with `docker import`. Skipped when the image exists with
#      the same recipe; otherwise re-imported from the cached root-filesystem tarball
#      ($SC_DOCKER_CACHE/base-<recipe>.tar) when there is one; otherwise debootstrapped (~1 min).
#   2. the wheels of the project's dependencies, downloaded (or built, for sdists) on this host
#      into deploy/wheels/ (git-ignored, kept between runs): skipped while pyproject.toml's hash
#      (and the host's Python) are the ones recorded in deploy/wheels/.key; a checkout without
#      them (a fresh clone) copies them from $SC_DOCKER_CACHE/wheels-<key>/ when an earlier build
#      left them there (the same files: docker's layer cache then holds for the dependency stage).
#   3. the project image (SC_IMAGE, default shared-control-rig:latest) from ./Dockerfile with
#      BASE_IMAGE=the base image, pip installing from deploy/wheels with --no-index; docker's
#      layer cache makes a rebuild with unchanged pyproject.toml take seconds.
#
# --ros: the ROS bridge's image instead (docker-compose.ros.yml): the base also gets Debian's
#   rospy, actionlib, genpy and the sensor/geometry/trajectory messages from debootstrap (SC_BASE_IMAGE default
#   sc-rig-base-ros:bookworm), and the project image built on it is SC_IMAGE default
#   shared-control-rig-ros:latest. Same Dockerfile, same wheels, no network in the docker build.
#
# Usage: deploy/build-images.sh [--base-only] [--no-project] [--ros]
# Environment: SC_BASE_IMAGE, SC_IMAGE, SC_DOCKER_CACHE (default ~/.cache/sc-rig-docker),
#   PYTHON (Python 3.11 used for pip; default .venv/bin/python, else python3),
#   DEBIAN_MIRROR (default http://deb.debian.org/debian).
# Needs root for debootstrap (only when the base image is built), docker, and on first use
# apt packages debootstrap and docker.io. Prints the seconds each step took.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
ros=0
for arg in "$@"; do if [[ $arg == --ros ]]; then ros=1; fi; done
if [[ $ros == 1 ]]; then
    BASE_IMAGE=${SC_BASE_IMAGE:-sc-rig-base-ros:bookworm}
    IMAGE=${SC_IMAGE:-shared-control-rig-ros:latest}
else
    BASE_IMAGE=${SC_BASE_IMAGE:-sc-rig-base:bookworm}
    IMAGE=${SC_IMAGE:-shared-control-rig:latest}
fi
CACHE=${SC_DOCKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/sc-rig-docker}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
WHEELS=deploy/wheels
if [[ -z ${PYTHON:-} ]]; then
    if [[ -x .venv/bin/python ]]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
base_only=0 project=1
for arg in "$@"; do
    case $arg in
        --base-only) base_only=1 ;;
        --no-project) project=0 ;;
        --ros) ;;
        -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
        *) echo "build-images: unknown argument $arg" >&2; exit 2 ;;
    esac
done

log() { echo "build-images: $*" >&2; }
now() { date +%s.%N; }
took() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# --- 1. base image --------------------------------------------------------------------------
SUITE=bookworm
INCLUDE=python3,python3-venv,python3-pip,libgomp1,libquadmath0  # pinocchio needs libgomp, boost libquadmath
ROS_PACKAGES="python3-rospy python3-sensor-msgs python3-geometry-msgs python3-actionlib python3-genpy python3-trajectory-msgs"
FLAVOUR=""
if [[ $ros == 1 ]]; then
    INCLUDE=$INCLUDE,${ROS_PACKAGES// /,}
    FLAVOUR=ros-
fi
RECIPE="debootstrap --variant=minbase --include=$INCLUDE $SUITE; trimmed; v1"
KEY=$(printf '%s' "$RECIPE" | sha256sum | cut -c1-16)
TARBALL=$CACHE/base-$FLAVOUR$SUITE-$KEY.tar

build_base() {
    local t0 have
    t0=$(now)
    have=$(docker image inspect --format '{{ index .Config.Labels "sc.base.recipe" }}' "$BASE_IMAGE" 2>/dev/null || true)
    if [[ $have == "$KEY" ]]; then
        log "base image $BASE_IMAGE is up to date (recipe $KEY)"
        echo "time base_image_s=$(took "$t0") (cached image)"
        return
    fi
    mkdir -p "$CACHE"
    if [[ ! -s $TARBALL ]]; then
        command -v debootstrap >/dev/null || { log "debootstrap is missing (apt-get install -y debootstrap)"; exit 1; }
        [[ $(id -u) == 0 ]] || { log "debootstrap needs root"; exit 1; }
        local rootfs
        rootfs=$(mktemp -d "$CACHE/rootfs.XXXXXX")
        trap 'rm -rf "$rootfs"' EXIT
        log "debootstrap $SUITE into $rootfs (about a minute)"
        debootstrap --variant=minbase --include="$INCLUDE" "$SUITE" "$rootfs" "$MIRROR" >"$CACHE/debootstrap.log" 2>&1 \
            || { tail -20 "$CACHE/debootstrap.log" >&2; log "debootstrap failed (log: $CACHE/debootstrap.log)"; exit 1; }
        # Trim what a container never uses: package caches and lists, docs, man pages, locales.
        rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
               "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* \
               "$rootfs"/usr/share/locale/* "$rootfs"/var/log/*.log "$rootfs"/etc/resolv.conf \
               "$rootfs"/etc/hostname
        tar --numeric-owner -C "$rootfs" -cf "$TARBALL.tmp" . && mv "$TARBALL.tmp" "$TARBALL"
        find "$CACHE" -maxdepth 1 -name "base-$FLAVOUR$SUITE-*.tar" ! -path "$TARBALL" -delete  # this flavour's other recipes
        rm -rf "$rootfs"
        trap - EXIT
    else
        log "importing the cached root filesystem $TARBALL"
    fi
    local old
    old=$(docker image inspect --format '{{.Id}}' "$BASE_IMAGE" 2>/dev/null || true)
    docker import --change "LABEL sc.base.recipe=$KEY" --change 'ENV LANG=C.UTF-8' --change 'CMD ["/bin/bash"]' \
        "$TARBALL" "$BASE_IMAGE" >/dev/null
    if [[ -n $old ]]; then docker image rm "$old" >/dev/null 2>&1 || true; fi  # fails while images use it
    log "base image $BASE_IMAGE built"
    echo "time base_image_s=$(took "$t0")"
}

# --- 2. wheels ------------------------------------------------------------------------------
wheel_key() {
    { sha256sum pyproject.toml; "$PYTHON" -c 'import sys, platform; print(sys.version_info[:2], platform.machine())'; } \
        | sha256sum | cut -c1-16
}

build_wheels() {
    local t0 key tmp
    t0=$(now)
    key=$(wheel_key)
    if [[ -f $WHEELS/.key && $(cat "$WHEELS/.key") == "$key" ]]; then
        log "wheels in $WHEELS are up to date (key $key)"
        echo "time wheels_s=$(took "$t0") (cached)"
        return
    fi
    local stash=$CACHE/wheels-$key
    if [[ -f $stash/.key && $(cat "$stash/.key") == "$key" ]] && ls "$stash"/*.whl >/dev/null 2>&1; then
        rm -f "$WHEELS"/*.whl
        cp -p "$stash"/*.whl "$WHEELS"/
        cp "$stash/.key" "$WHEELS/.key"
        log "wheels copied from $stash (key $key)"
        echo "time wheels_s=$(took "$t0") (cached in $CACHE)"
        return
    fi
    "$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version' \
        || { log "$PYTHON is not Python 3.11, the base image's"; exit 1; }
    tmp=$(mktemp -d "$WHEELS/.new.XXXXXX")
    trap 'rm -rf "$tmp"' EXIT
    "$PYTHON" -c 'import tomllib, sys
p = tomllib.load(open("pyproject.toml", "rb"))["project"]
print("\n".join(p["dependencies"] + p["optional-dependencies"]["gamepad"]))' >"$tmp/requirements.txt"
    log "pip wheel of pyproject.toml's dependencies into $WHEELS"
    # pip wheel: binary wheels are copied as they are, sdists (evdev) are built here, for this
    # Python and glibc (bookworm's, like the base image's). Existing wheels are offered first.
    "$PYTHON" -m pip wheel --quiet --disable-pip-version-check --wheel-dir "$tmp" --find-links "$WHEELS" \
        -r "$tmp/requirements.txt"
    rm -f "$WHEELS"/*.whl
    mv "$tmp"/*.whl "$WHEELS"/
    rm -rf "$tmp"
    trap - EXIT
    echo "$key" >"$WHEELS/.key"
    # Kept for the next checkout (only this key's: the others are of an older pyproject.toml).
    mkdir -p "$CACHE"
    rm -rf "$stash.tmp"
    mkdir "$stash.tmp"
    cp -p "$WHEELS"/*.whl "$WHEELS/.key" "$stash.tmp"/
    find "$CACHE" -maxdepth 1 -name 'wheels-*' -type d ! -path "$stash.tmp" -exec rm -rf {} +
    mv "$stash.tmp" "$stash"
    log "$(ls "$WHEELS"/*.whl | wc -l) wheels, $(du -sh "$WHEELS" | cut -f1)"
    echo "time wheels_s=$(took "$t0")"
}

# --- 3. project image ----------------------------------------------------------------------
build_project() {
    local t0
    t0=$(now)
    [[ -f node_modules/three/package.json && -f node_modules/iwer/package.json ]] \
        || { log "node_modules/three and node_modules/iwer are missing: run npm ci (make venv) first"; exit 1; }
    log "docker build $IMAGE from $BASE_IMAGE"
    mkdir -p "$CACHE"
    # The dependency stage is tagged too (IMAGE-deps, its id read from the build's log), so that
    # the images a rebuild replaces can be removed instead of piling up untagged; docker's
    # layer cache (the intermediate images of the tagged ones) is kept.
    local old_image old_deps deps
    old_image=$(docker image inspect --format '{{.Id}}' "$IMAGE" 2>/dev/null || true)
    old_deps=$(docker image inspect --format '{{.Id}}' "$IMAGE-deps" 2>/dev/null || true)
    local ros_arg=()
    if [[ $ros == 1 ]]; then ros_arg=(--build-arg "ROS_PACKAGES=$ROS_PACKAGES"); fi
    DOCKER_BUILDKIT=0 docker build --network host --build-arg BASE_IMAGE="$BASE_IMAGE" "${ros_arg[@]}" -t "$IMAGE" . \
        >"$CACHE/build.log" 2>&1 || { tail -30 "$CACHE/build.log" >&2; log "docker build failed (log: $CACHE/build.log)"; exit 1; }
    # The last " ---> ID" before the second FROM is the dependency stage's image.
    deps=$(awk '/^Step [0-9]+\/[0-9]+ : FROM /{ if (++n == 2) { print id; exit } } /^ ---> [0-9a-f]+$/{ id = $2 }' "$CACHE/build.log")
    if [[ -n $deps ]]; then docker tag "$deps" "$IMAGE-deps"; fi
    for old in "$old_image" "$old_deps"; do
        if [[ -n $old ]] && [[ -z $(docker image inspect --format '{{.RepoTags}}' "$old" 2>/dev/null | tr -d '[]') ]]; then
            docker image rm "$old" >/dev/null 2>&1 || true
        fi
    done
    echo "time project_image_s=$(took "$t0")"
}

build_base
[[ $base_only == 1 ]] && exit 0
build_wheels
[[ $project == 1 ]] && build_project
exit 0
