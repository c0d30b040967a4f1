"""The committed training log of a policy (``FAMILY__METHOD.log.csv`` beside its ``.pt``): one row per validation.

A run's full ``log.csv`` has a row per episode (hundreds per run). The committed log keeps the validation rows
only, each with the training diagnostics averaged over the episodes since the previous validation row:

| column | meaning |
| --- | --- |
| ``episode``, ``env_steps``, ``updates``, ``wall_time_s`` | where the validation happened |
| ``explained_variance``, ``entropy_HEAD``, ``mean_reward``, ``multiplier_*`` | window means |
| ``train_c2_satisfied_fraction`` | window mean |
| ``val_*`` | ``agents.validation.COLUMNS`` |
| ``best`` | 1 on the row whose policy the ``.pt`` holds |
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .checkpoint import write_text_atomic
from .validation import COLUMNS as VALIDATION_COLUMNS

POINT = ("episode", "env_steps", "updates", "wall_time_s")
"""Columns taken from the validation row itself."""
WINDOW_PREFIXES = ("explained_variance", "entropy_", "mean_reward", "train_c2_satisfied_fraction", "multiplier_")
"""Columns (by prefix) averaged over the window of episodes since the previous validation."""


def compact_log(full_log: Path, best_episode: int) -> pd.DataFrame:
    """The committed log of the run whose per-episode ``log.csv`` is ``full_log`` (see the module's table)."""
    return compact_frame(pd.read_csv(full_log), best_episode)


def compact_frame(df: pd.DataFrame, best_episode: int) -> pd.DataFrame:
    """``compact_log`` of a per-episode log already read (``agents.mappo_train``'s rows, one per iteration)."""
    validated = df[VALIDATION_COLUMNS[0]].notna()
    window = validated.cumsum().shift(fill_value=0)      # validations before the row: a validation closes its window
    windowed = [c for c in df.columns if c.startswith(WINDOW_PREFIXES)]
    means = df.groupby(window)[windowed].mean().iloc[:int(validated.sum())]
    rows = df[validated].reset_index(drop=True)
    out = pd.concat([rows[list(POINT)], means.reset_index(drop=True), rows[list(VALIDATION_COLUMNS)]], axis=1)
    out["best"] = (out["episode"] == best_episode).astype(int)
    return out


def write_compact_log(full_log: Path, best_episode: int, path: Path) -> None:
    """Write ``compact_log`` to ``path`` atomically (6 significant digits)."""
    write_text_atomic(compact_log(full_log, best_episode).to_csv(index=False, float_format="%.6g"), path)
