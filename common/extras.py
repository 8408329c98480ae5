"""Optional packages and the extras of pyproject.toml that bring them: a command that needs one
that is not installed says which extra to install instead of ending in a traceback."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

__all__ = ["DIST", "EXTRAS", "MissingExtra", "needs"]

DIST = "shared-control-rig"
#: extra -> the top-level modules it installs (pyproject.toml's [project.optional-dependencies]).
EXTRAS = {
    "analysis": ("pandas", "pingouin", "matplotlib"),
    "gamepad": ("evdev",),
    "power": ("dask", "distributed", "statsmodels", "pandas", "pingouin", "matplotlib"),
}


class MissingExtra(ImportError):
    """A package of an extra is not installed; the message names the extra and how to get it."""


@contextmanager
def needs(extra: str, what: str) -> Iterator[None]:
    """Run the block's imports; a missing package of ``extra`` becomes a MissingExtra naming it.
    Any other missing module stays the ModuleNotFoundError it is (a real bug, not an extra)."""
    try:
        yield
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] not in EXTRAS[extra]:
            raise
        raise MissingExtra(
            f"{what} needs {exc.name}, which is not installed: pip install '{DIST}[{extra}]'", name=exc.name
        ) from exc
