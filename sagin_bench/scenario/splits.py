"""The three instance sets of every family, stated once (docs/scenarios.md): everything that trains, selects or
scores imports them from here.

- **training**: instance numbers ``TRAINING_FIRST`` (1000) and up. The learned solvers train on a fresh one per
  episode (``agents.train --train-instances fresh``: instance 1000 + e in episode e; ``agents.mappo_train``:
  1000 + iteration), so a policy never sees the same instance twice and never a validation or test instance.
- **validation**: ``VALIDATION`` (100-199): choosing recipes, hyperparameters and the "best" method; never
  tabulated as results.
- **test**: ``TEST`` (0-19): the instances the tables report.

Instances outside the three (20-99, 200-999) belong to no set: free for checks of a finding on fresh instances
(issue 24 reruns 20-39), never for training.
"""

from __future__ import annotations

from typing import Literal

TRAINING_FIRST = 1000
"""The first training instance; every instance number at or above it is a training instance."""
VALIDATION = range(100, 200)
"""Validation instances: selection only, never tabulated."""
TEST = range(0, 20)
"""Test instances: what the tables report."""

SplitName = Literal["test", "validation"]
SPLITS: dict[str, range] = {"test": TEST, "validation": VALIDATION}
"""The sets a sweep can be asked for by name (``python -m sagin_bench.run --split``); training instances are drawn
fresh by the trainers, not swept."""


def split_instances(name: str) -> list[int]:
    """The instance numbers of split ``name`` (``test`` or ``validation``), ascending; ``KeyError`` otherwise."""
    return list(SPLITS[name])


def is_training(instance: int) -> bool:
    """Whether ``instance`` is a training instance (>= ``TRAINING_FIRST``)."""
    return instance >= TRAINING_FIRST


def split_of(instance: int) -> str:
    """``test``, ``validation``, ``training`` or ``none`` (an instance outside the three sets)."""
    if is_training(instance):
        return "training"
    return next((name for name, members in SPLITS.items() if instance in members), "none")
