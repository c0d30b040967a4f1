"""The three instance sets of every family, stated once (docs/scenarios.md): everything that trains, selects or
scores imports them from here.

- **training**: instance numbers ``TRAINING_FIRST`` (1000) and up. The learned solvers train on a fresh one per
  episode (``agents.train --train-instances fresh``: instance 1000 + e in episode e; ``agents.mappo_train``:
  1000 + iteration), so a policy never sees the same instance twice and never a validation or test instance.
- **validation**: ``VALIDATION`` (100-199): choosing recipes, hyperparameters and the "best" method; never
  tabulated as results.
- **test**: ``TEST`` (0-19): the instances the tables report.

A sweep of a set by name (``python -m sagin_bench.run --split``, what ``make results`` and ``make validation`` run)
scores its first ``sweep_size`` instances: every test instance, except for a family in ``SHORT_TEST`` (whose oracle
needs more than a minute per instance), which gets its first ``SHORT_TEST[family]``; and the first
``VALIDATION_SWEEP`` validation instances. The report states each family's instance count.

Instances outside the three (20-99, 200-999) belong to no set: free for checks of a finding on fresh instances
(``REVERSAL``, 20-39: ``make reversal-check`` reruns two families there), never for training.
"""

from __future__ import annotations

from typing import Literal

TRAINING_FIRST = 1000
"""The first training instance; every instance number at or above it is a training instance."""
VALIDATION = range(100, 200)
"""Validation instances: selection only, never tabulated."""
TEST = range(0, 20)
"""Test instances: what the tables report."""

REVERSAL = range(20, 40)
"""Fresh instances of no set, on which ``make reversal-check`` asks whether the test set's verdicts hold."""
SHORT_TEST: dict[str, int] = {"swarm": 10}
"""Test instances swept for a family whose oracle needs more than a minute per instance (``swarm``: ``nlp_oracle``
207 s, ``sca_oracle`` 94 s per instance in the records of 2026-12-15), the first of ``TEST``; every other family
sweeps all of ``TEST``."""
VALIDATION_SWEEP = 20
"""Validation instances a ``--split validation`` sweep scores (the first of ``VALIDATION``, 100-119): enough to
choose the best learned solver and heuristic per family (``make validation``)."""

SplitName = Literal["test", "validation"]
SPLITS: dict[str, range] = {"test": TEST, "validation": VALIDATION}
"""The sets a sweep can be asked for by name (``python -m sagin_bench.run --split``); training instances are drawn
fresh by the trainers, not swept."""


def split_instances(name: str) -> list[int]:
    """Every instance number of split ``name`` (``test`` or ``validation``), ascending; ``KeyError`` otherwise."""
    return list(SPLITS[name])


def sweep_size(name: str, family: str) -> int:
    """How many of split ``name``'s instances a sweep of ``family`` scores (see the module docstring)."""
    members = SPLITS[name]
    if name == "test":
        return min(SHORT_TEST.get(family, len(members)), len(members))
    return min(VALIDATION_SWEEP, len(members))


def sweep_instances(name: str, family: str) -> list[int]:
    """The instances a ``--split name`` sweep of ``family`` scores: the first ``sweep_size(name, family)`` of the
    split, ascending; ``KeyError`` for an unknown split."""
    return split_instances(name)[:sweep_size(name, family)]


def is_training(instance: int) -> bool:
    """Whether ``instance`` is a training instance (>= ``TRAINING_FIRST``)."""
    return instance >= TRAINING_FIRST


def split_of(instance: int) -> str:
    """``test``, ``validation``, ``training`` or ``none`` (an instance outside the three sets)."""
    if is_training(instance):
        return "training"
    return next((name for name, members in SPLITS.items() if instance in members), "none")
