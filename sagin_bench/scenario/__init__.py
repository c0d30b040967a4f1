"""Scenarios: the sagin-scenario/1 instance, the family TOMLs, and seeded instance generation."""

from __future__ import annotations

from pathlib import Path

from .family import Family, FamilySpec, family_names, load_family
from .generate import make_instance
from .model import Scenario, load_scenario_file, save_scenario_file, scenario_from_dict

__all__ = ["Family", "FamilySpec", "Scenario", "family_names", "load_family", "load_scenario",
           "load_scenario_file", "make_instance", "save_scenario_file", "scenario_from_dict"]


def load_scenario(family_or_file: str, instance: int = 0) -> Scenario:
    """A scenario from a family name, a family TOML path (instance ``instance``), or a sagin-scenario/1 JSON file."""
    if Path(family_or_file).suffix == ".json":
        return load_scenario_file(family_or_file)
    return make_instance(load_family(family_or_file), instance)
