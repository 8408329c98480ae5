"""Trim a virtualenv for the runtime image: drop what no import at run time reads.

Usage: python3 trim-venv.py VENV. Removes packages' test suites, the C++ headers, static
libraries, CMake/pkg-config files, tools, docs and man pages that pinocchio's cmeel wheels
ship (cmeel.prefix), and turns the identical copies of a shared library that wheels carry
(libX.so, libX.so.6, libX.so.6.0.5: wheels cannot hold symlinks) into symlinks to one copy.
Prints the megabytes saved.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path


def size(path: Path) -> int:
    if path.is_symlink() or path.is_file():
        return path.lstat().st_size
    return sum(p.lstat().st_size for p in path.rglob("*") if not p.is_dir() or p.is_symlink())


def remove(path: Path) -> int:
    if not path.exists() and not path.is_symlink():
        return 0
    n = size(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()
    return n


def trim(venv: Path) -> int:
    saved = 0
    site = next(venv.glob("lib/python3*/site-packages"))
    for tests in [p for p in site.glob("*/tests") if p.is_dir()] + [p for p in site.glob("*/*/tests") if p.is_dir()]:
        if tests.parent.name not in ("numpy", "testing"):  # numpy.testing imports nothing from tests
            saved += remove(tests)
    prefix = site / "cmeel.prefix"
    if prefix.is_dir():
        for rel in ("include", "bin", "share/doc", "share/man", "lib/cmake", "lib/pkgconfig"):
            saved += remove(prefix / rel)
        for static in list(prefix.rglob("*.a")):
            saved += remove(static)
    saved += dedupe_libraries(site)
    return saved


def dedupe_libraries(site: Path) -> int:
    """Identical files named libX.so* in one directory become symlinks to the longest name."""
    saved = 0
    groups: dict[tuple[Path, str, int], list[Path]] = {}
    for lib in site.rglob("*.so*"):
        if lib.is_symlink() or not lib.is_file() or ".so" not in lib.name:
            continue
        stem = lib.name.split(".so", 1)[0]
        groups.setdefault((lib.parent, stem, lib.stat().st_size), []).append(lib)
    for (_parent, _stem, _size), files in groups.items():
        if len(files) < 2:
            continue
        by_hash: dict[str, list[Path]] = {}
        for f in files:
            by_hash.setdefault(hashlib.sha256(f.read_bytes()).hexdigest(), []).append(f)
        for same in by_hash.values():
            keep = max(same, key=lambda p: len(p.name))
            for dup in same:
                if dup != keep:
                    saved += dup.stat().st_size
                    dup.unlink()
                    os.symlink(keep.name, dup)
    return saved


if __name__ == "__main__":
    print(f"trim-venv: {trim(Path(sys.argv[1])) / 1e6:.0f} MB removed")
