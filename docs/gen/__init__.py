"""The manual's generated reference pages (mkdocs-gen-files runs pages.py at build time)."""
