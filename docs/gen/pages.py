"""mkdocs-gen-files script (mkdocs.yml): writes the reference pages from the code at build time."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # mkdocs runs this file by path; the project imports from its root
    sys.path.insert(0, str(ROOT))

import mkdocs_gen_files  # noqa: E402

from docs.gen import flags, messages, settings  # noqa: E402

for name, module in (("topics", messages), ("flags", flags), ("settings", settings)):
    with mkdocs_gen_files.open(f"reference/{name}.md", "w") as page:
        page.write(module.page())
