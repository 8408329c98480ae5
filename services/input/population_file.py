"""A simulated-operator population as a TOML file: what ``rig fit`` writes and ``rig power`` (and
any simulated study) reads.

    [parameters.beta]            # one table per varying OperatorConfig field
    distribution = "lognormal"   # the only one: every fitted parameter is positive
    median = 1.98                # median * exp(sigma * z), z ~ N(0, 1), clipped to [lo, hi]
    sigma = 0.14
    lo = 0.5
    hi = 50.0

    [fixed]                      # OperatorConfig fields that differ from the defaults (optional)
    switch_cost = 0.3

Any other table (``[fit]``, ``[[participants]]``: what the fit estimated, its quality) is kept
for people to read and ignored here. ``beta``, ``decision_period_s`` and ``reaction_delay_s``
take the participant's first three normals whatever the file's order (``Population``), so a
file with the default's three parameters draws exactly the default's participants.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from services.input.operator_config import OperatorConfig
from services.input.population import FITTED, Lognormal, Population

__all__ = ["PopulationFileError", "load_population", "population_document", "write_population"]

_FIRST = ("beta", "decision_period_s", "reaction_delay_s")
_KEYS = ("median", "sigma", "lo", "hi")


class PopulationFileError(ValueError):
    """A population file that cannot be used; the message names the file and the field."""


def load_population(path: str | Path) -> Population:
    """The population of ``path`` (see the module docstring)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise PopulationFileError(f"{path}: {e}") from e
    params = doc.get("parameters")
    if not isinstance(params, dict) or not params:
        raise PopulationFileError(f"{path}: no [parameters.NAME] table (one per varying OperatorConfig field)")
    known = {f.name for f in fields(OperatorConfig)}
    dists: dict[str, Lognormal] = {}
    for name, table in params.items():
        where = f"{path}: [parameters.{name}]"
        if name not in known:
            raise PopulationFileError(f"{where}: not an OperatorConfig field (one of {', '.join(sorted(known))})")
        if not isinstance(table, dict) or table.get("distribution", "lognormal") != "lognormal":
            raise PopulationFileError(f'{where}: distribution must be "lognormal"')
        missing = [k for k in _KEYS if not isinstance(table.get(k), (int, float))]
        if missing:
            raise PopulationFileError(f"{where}: needs the numbers {', '.join(missing)}")
        try:
            dists[name] = Lognormal(*(float(table[k]) for k in _KEYS))
        except ValueError as e:
            raise PopulationFileError(f"{where}: {e}") from e
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise PopulationFileError(f"{path}: [fixed] must be a table of OperatorConfig fields")
    clash = sorted(set(fixed) & set(dists))
    if clash:
        raise PopulationFileError(f"{path}: {', '.join(clash)} both varying ([parameters]) and [fixed]")
    unknown = sorted(set(fixed) - known)
    if unknown:
        raise PopulationFileError(f"{path}: [fixed] {', '.join(unknown)}: not OperatorConfig fields")
    try:
        base = replace(OperatorConfig(), **fixed)
    except (TypeError, ValueError) as e:
        raise PopulationFileError(f"{path}: [fixed] {e}") from e
    # The first three keep their places (and their defaults when the file does not vary them).
    first = {name: dists.pop(name) if name in dists else _fixed_at(FITTED, name, base) for name in _FIRST}
    return Population(**first, base=base, more=tuple(dists.items()))


def _fixed_at(default: Population, name: str, base: OperatorConfig) -> Lognormal:
    """A parameter the file does not vary: the default population's distribution, unless [fixed]
    sets it (then a point mass there)."""
    value = getattr(base, name)
    if value != getattr(OperatorConfig(), name):
        return Lognormal(value, 0.0, value, value)
    return getattr(default, name)


def population_document(population: Population, **extra: Any) -> dict:
    """The TOML document of ``population`` (plus ``extra`` tables, e.g. ``fit=...``)."""
    doc: dict[str, Any] = {
        "parameters": {
            name: {"distribution": "lognormal", **{k: getattr(d, k) for k in _KEYS}}
            for name, d in population.distributions.items()
        }
    }
    default = OperatorConfig()
    fixed = {
        f.name: getattr(population.base, f.name)
        for f in fields(OperatorConfig)
        if getattr(population.base, f.name) != getattr(default, f.name) and f.name not in population.distributions
    }
    if fixed:
        doc["fixed"] = fixed
    doc.update(extra)
    return doc


def write_population(path: str | Path, population: Population, **extra: Any) -> None:
    """Write ``population`` to ``path`` as TOML (atomically: a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(tomli_w.dumps(population_document(population, **extra)))
    tmp.replace(path)
