"""Which files of node_modules the web client loads, for a wheel to carry them.

In the checkout the viz bridge serves ``/vendor/three/...`` and ``/vendor/iwer/...`` straight from
``node_modules`` (``npm ci``); an installed copy has no node_modules, so the build (setup.py)
copies these files into the package's ``vendor/`` folder and the bridge serves that instead.
The list is worked out, not written down: every module specifier in the client's scripts,
resolved through web/index.html's import map, then every import of those files in turn. So a
new ``three/addons/...`` import in client.js is in the next wheel without anyone listing it.

Standard library only: setup.py loads this file by its path, before anything is installed.
"""

from __future__ import annotations

import json
import posixpath
import re
from pathlib import Path

__all__ = ["PACKAGES", "import_map", "needed_files"]

#: The node packages the bridge serves under /vendor/.
PACKAGES = ("three", "iwer")
#: Served beside the modules: the page reads three's package.json (its 503 check), and the
#: licences go wherever the code goes.
ALWAYS = ("package.json", "LICENSE")
#: A statement at a line's start: ``import ... from 'x'``, ``export ... from 'x'``, ``import 'x'``
#: (a bundle's text and comments hold such words too, never at a line's start).
_STATIC = re.compile(r"""^\s*(?:(?:import|export)\b[^;'"]*?\bfrom|import)\s*['"]([^'"\n]+)['"]""", re.M)
#: ``import('x')``, which the client's own scripts use (client.js loads iwer on demand).
_DYNAMIC = re.compile(r"""\bimport\(\s*['"]([^'"\n]+)['"]\s*\)""")
_IMPORT_MAP = re.compile(r'<script type="importmap">(.*?)</script>', re.S)


def import_map(index_html: str) -> dict[str, str]:
    """The page's import map: bare specifier (or prefix ending in /) -> path under node_modules."""
    found = _IMPORT_MAP.search(index_html)
    if found is None:
        raise ValueError("web/index.html has no import map")
    imports = json.loads(found.group(1))["imports"]
    return {name: target.removeprefix("/vendor/") for name, target in imports.items()}


def _resolve(spec: str, importer: str | None, mapping: dict[str, str]) -> str | None:
    """The node_modules path ``spec`` names, or None for the client's own files."""
    if spec.startswith(("./", "../")):
        return None if importer is None else posixpath.normpath(posixpath.join(posixpath.dirname(importer), spec))
    if spec in mapping:
        return mapping[spec]
    prefixes = [p for p in mapping if p.endswith("/") and spec.startswith(p)]
    if not prefixes:
        raise ValueError(f"{spec!r} (imported by {importer or 'the client'}) is not in web/index.html's import map")
    longest = max(prefixes, key=len)
    return mapping[longest] + spec[len(longest) :]


def needed_files(node_modules: Path, web_dir: Path) -> list[str]:
    """Paths under ``node_modules`` (``three/build/three.module.js``, ...) the client loads."""
    mapping = import_map((web_dir / "index.html").read_text())
    todo: list[str] = []
    for script in sorted(web_dir.rglob("*.js")) + sorted(web_dir.rglob("*.html")):
        text = script.read_text()
        todo += [r for s in _STATIC.findall(text) + _DYNAMIC.findall(text) if (r := _resolve(s, None, mapping))]
    needed = {f"{package}/{name}" for package in PACKAGES for name in ALWAYS}
    while todo:
        rel = todo.pop()
        if rel in needed:
            continue
        path = node_modules / rel
        if not path.is_file():
            raise FileNotFoundError(f"the web client loads {path}, which is missing: run npm ci first")
        needed.add(rel)
        if rel.endswith(".js"):
            todo += [r for s in _STATIC.findall(path.read_text(encoding="utf-8")) if (r := _resolve(s, rel, mapping))]
    missing = [rel for rel in needed if not (node_modules / rel).is_file()]
    if missing:
        raise FileNotFoundError(f"missing under {node_modules}: {', '.join(sorted(missing))}: run npm ci first")
    return sorted(needed)
