"""Scenarios: the sagin-scenario/1 instance, the family TOMLs, and seeded instance generation."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ScenarioError
from .family import Family, FamilySpec, family_names, load_family
from .generate import make_instance
from .model import MAX_INSTANCE, Scenario, load_scenario_file, save_scenario_file, scenario_from_dict

__all__ = ["Family", "FamilySpec", "Scenario", "family_names", "load_family", "load_scenario",
           "load_scenario_file", "make_instance", "save_scenario_file", "scenario_from_dict"]


def load_scenario(family_or_file: str, instance: int | None = None) -> Scenario:
    """A scenario from a family name or family TOML path (instance ``instance``, default 0), or from a
    sagin-scenario/1 file (any other existing file), whose own instance ``instance`` must match if given.
    ``instance`` must be an integer in [0, 2^31 - 1] (``ScenarioError`` otherwise, as on the command line)."""
    if not isinstance(family_or_file, (str, os.PathLike)):
        raise ScenarioError("load_scenario", "scenario", f"must be a family name or a file path (got "
                            f"{type(family_or_file).__name__})")
    if instance is not None and (isinstance(instance, bool) or not isinstance(instance, int)
                                 or not 0 <= instance <= MAX_INSTANCE):
        raise ScenarioError(str(family_or_file), "instance", f"must be an integer in [0, {MAX_INSTANCE}] (got "
                            f"{instance!r:.40})")
    path = Path(family_or_file)
    if path.suffix == ".json" or (path.suffix != ".toml" and os.path.lexists(path)):
        sc = load_scenario_file(path)      # refuses a missing path, a directory, a FIFO or a device, naming it
        if instance is not None and instance != sc.instance:
            raise ScenarioError(str(path), "instance", f"the file holds instance {sc.instance}, not {instance}")
        return sc
    return make_instance(load_family(family_or_file), 0 if instance is None else instance)
