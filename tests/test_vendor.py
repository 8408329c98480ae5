"""services/viz_bridge/vendor.py: the files of node_modules the web client loads, which the wheel
carries (setup.py). Worked out from the client's imports, so these check the working out."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.viz_bridge.vendor import import_map, needed_files
from services.viz_bridge.web_view import WEB_DIR

ROOT = Path(__file__).resolve().parents[1]


def test_the_real_client_needs_three_its_core_two_addons_and_iwer():
    assert (ROOT / "node_modules" / "three" / "package.json").is_file(), "run `npm ci` (the set-up does)"
    files = needed_files(ROOT / "node_modules", WEB_DIR)
    assert set(import_map((WEB_DIR / "index.html").read_text()).values()) - {"three/examples/jsm/"} <= set(files)
    assert {
        "three/build/three.core.js",
        "three/examples/jsm/controls/OrbitControls.js",
        "three/examples/jsm/webxr/XRButton.js",
        "three/package.json",
        "iwer/LICENSE",
    } <= set(files)
    assert not [f for f in files if "webgpu" in f or f.endswith(".cjs")]  # only what the page loads


def _client(tmp_path: Path, script: str) -> tuple[Path, Path]:
    web, nm = tmp_path / "web", tmp_path / "node_modules"
    web.mkdir()
    imports = {
        "three": "/vendor/three/build/three.module.js",
        "three/addons/": "/vendor/three/examples/jsm/",
        "iwer": "/vendor/iwer/build/iwer.module.js",
    }
    (web / "index.html").write_text(f'<script type="importmap">\n{json.dumps({"imports": imports})}\n</script>')
    (web / "client.js").write_text(script)
    for rel, text in {
        "three/build/three.module.js": "import { A } from './three.core.js';\nexport { A };\n",
        "three/build/three.core.js": "// text that says: import it from 'nowhere'\nexport const A = 1;\n",
        "three/build/three.webgpu.js": "export const B = 2;\n",
        "three/examples/jsm/lines/Line2.js": "import {\n  A,\n} from 'three';\n"
        "import { S } from './LineSegments2.js';\n",
        "three/examples/jsm/lines/LineSegments2.js": "export const S = 3;\n",
        "iwer/build/iwer.module.js": "export const X = 4;\n",
    }.items():
        (nm / rel).parent.mkdir(parents=True, exist_ok=True)
        (nm / rel).write_text(text)
    for package in ("three", "iwer"):
        (nm / package / "package.json").write_text("{}")
        (nm / package / "LICENSE").write_text("MIT")
    return nm, web


def test_a_new_addon_import_brings_the_files_it_imports_in_turn(tmp_path):
    nm, web = _client(
        tmp_path,
        "import * as THREE from 'three';\n"
        "import { Line2 } from 'three/addons/lines/Line2.js';\n"
        "const iwer = await import('iwer');\nimport { k } from './keys.js';\n",
    )
    assert needed_files(nm, web) == sorted(
        [
            "iwer/LICENSE",
            "iwer/build/iwer.module.js",
            "iwer/package.json",
            "three/LICENSE",
            "three/build/three.core.js",
            "three/build/three.module.js",
            "three/examples/jsm/lines/Line2.js",
            "three/examples/jsm/lines/LineSegments2.js",
            "three/package.json",
        ]
    )


def test_an_import_the_map_does_not_know_or_a_missing_file_fails_the_build(tmp_path):
    nm, web = _client(tmp_path, "import { x } from 'left-pad';\n")
    with pytest.raises(ValueError, match="left-pad"):
        needed_files(nm, web)
    (web / "client.js").write_text("import { Gone } from 'three/addons/Gone.js';\n")
    with pytest.raises(FileNotFoundError, match="npm ci"):
        needed_files(nm, web)
