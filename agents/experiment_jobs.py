"""The MARL experiment's job list and what its kept files hold: the methods, families, alphas and seeds of
``agents.experiment`` (``planned_jobs``), the recipe every job trains with (``BASE``), and the readers of a job's kept
log and summary (``read_log``, ``read_summaries``, ``final_metrics``) and the rules built on them
(``is_finished``, ``strongest_baseline``). Both the runner (``agents.experiment``) and the report
(``agents.experiment_report``) import it; it imports neither.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import lzma
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sagin_bench.errors import InputError
from sagin_bench.strictjson import read_json

from .methods import METHODS
from .train import TrainConfig, with_defaults

FAMILIES = ("paper", "dense_gts")
"""The families trained on (instance 0 of each)."""
ALPHA = 0.9
"""The spatial discount (M23) of the method comparison."""
SEEDS = tuple(range(5))
"""Seeds of the method comparison."""
ALPHA_FAMILY = "paper"
"""The family of the alpha study."""
ALPHA_STUDY = (0.8, 0.9, 1.0)
"""The alpha study's spatial discounts (M23); its alpha = 0.9 runs are those of the method comparison."""
ALPHA_SEEDS = tuple(range(3))
"""Seeds of the alpha study."""
OURS = "neurcomm"
BASELINES = tuple(m for m in METHODS if m != OURS)
STEPS = 288_000
"""Env-steps per job: 900 updates of 20 slots x 16 copies (docs/marl.md)."""
BASE = TrainConfig(steps=STEPS, threads=1, eval_every=5, constraint="lagrangian")
"""Every job's training configuration but method, scenario, alpha and seed: the trainer's defaults (issue 11's
recipe: H = 64, ``aligned`` RIS mode, extended observation, 20-slot bootstrapped rollouts of 16 copies, PopArt,
per-UAV advantage normalisation, the per-GT C2 multipliers across episodes), a greedy evaluation every 5 episodes."""
FINAL_FRACTION = 0.1
""""Final" training metrics are means over the last this fraction of a run's episodes (at least one)."""
EVAL_SEEDS = (0, 1, 2)
"""Seeds of the trained policy's stochastic episodes on its instance (``Trainer.stochastic_score``: as the runner's
solver plays it), whose scores a summary holds beside the greedy evaluation's."""
SCORE_METRICS = ("stochastic_energy_per_bit_j", "stochastic_c2_satisfied_fraction", "stochastic_c2_feasible_fraction")


@dataclass(frozen=True)
class ExperimentJob:
    """One training run of the experiment."""

    family: str
    method: str
    alpha: float
    seed: int

    @property
    def label(self) -> str:
        """``FAMILY__METHOD__aALPHA__sSEED``: the run's folder name."""
        return f"{self.family}__{self.method}__a{self.alpha:g}__s{self.seed}"

    def config(self, base: TrainConfig) -> TrainConfig:
        return dataclasses.replace(base, method=self.method, scenario=self.family, alpha=self.alpha, seed=self.seed)


def comparison_jobs() -> list[ExperimentJob]:
    """The method comparison: every method x seed x family at ``ALPHA`` (``paper`` first)."""
    return [ExperimentJob(f, m, ALPHA, s) for f in FAMILIES for m in METHODS for s in SEEDS]


def alpha_jobs(method: str) -> list[ExperimentJob]:
    """The alpha study's runs of ``method`` beyond the method comparison (alpha != ``ALPHA``)."""
    return [ExperimentJob(ALPHA_FAMILY, method, a, s) for a in ALPHA_STUDY if a != ALPHA for s in ALPHA_SEEDS]


def planned_jobs(baseline: str | None) -> list[ExperimentJob]:
    """The whole job list once the strongest ``baseline`` is known (without it: all but its alpha jobs)."""
    return comparison_jobs() + alpha_jobs(OURS) + (alpha_jobs(baseline) if baseline else [])


# ---- the kept log and the summary ------------------------------------------------------------------

KEPT_LOG = "log.csv.xz"
"""A job's kept log in ``OUT/LABEL``: the trainer's CSV text, xz-compressed (a third of the plain CSV's bytes)."""


def read_log(path: Path) -> list[dict[str, str]]:
    """The rows of a trainer log (``LOG_COLUMNS``), as strings; a ``.xz`` path is decompressed first."""
    if path.suffix == ".xz":
        return list(csv.DictReader(io.StringIO(lzma.decompress(path.read_bytes()).decode())))
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _mean_of_last(rows: Sequence[dict[str, str]], key: str) -> float:
    values = [float(r[key]) for r in rows if r[key] != ""]
    if not values:
        return math.nan
    tail = values[-max(1, round(FINAL_FRACTION * len(values))):]
    return sum(tail) / len(tail)


TRAINING_METRICS = ("mean_reward", "spatial_reward", "mean_degree", "td_error", "advantage_error",
                    "explained_variance", "lagrangian", "train_c2_satisfied_fraction", "multiplier_mean")
"""The log columns whose final values a summary holds (beside the greedy policy's)."""


def final_metrics(rows: Sequence[dict[str, str]]) -> dict[str, float]:
    """A run's final metrics: mean reward (M22 scaled, per UAV and slot), mean M23 reward, mean neighbour count,
    TD error and advantage-estimation error as means over the last ``FINAL_FRACTION`` of its episodes; the greedy
    policy's energy per bit (J/bit, inf when it delivered nothing) and C2 satisfied fraction at its last
    evaluation."""
    graded = [r for r in rows if r["greedy_energy_per_bit_j"] != ""]
    last = graded[-1] if graded else None
    return {**{k: _mean_of_last(rows, k) for k in TRAINING_METRICS},
            "greedy_energy_per_bit_j": float(last["greedy_energy_per_bit_j"]) if last else math.nan,
            "greedy_c2_satisfied_fraction": float(last["greedy_c2_satisfied_fraction"]) if last else math.nan}


SUMMARY_TYPES: dict[str, type | tuple[type, ...]] = {
    "label": str, "family": str, "method": str, "alpha": (int, float), "seed": int, "steps": int, "env_steps": int,
    "updates": int, "train_wall_time_s": (int, float), "config": dict, "final": dict}
"""The keys of a job's summary.json that the runner and the report read, with their JSON types."""


def read_summary(path: Path, complete: bool = True) -> dict[str, Any]:
    """One job's summary.json, read strictly: a damaged or foreign file is an ``InputError`` naming it and the key.

    ``complete``: every key of ``SUMMARY_TYPES`` must be there (what the report reads; configuration fields it lacks
    read as their defaults, ``with_defaults``);
    else only ``steps`` and ``final`` (what deciding to skip, resume or retrain reads: a summary written by older
    code, with fewer keys, is retrained)."""
    summary = read_json(path, InputError)
    if not isinstance(summary, dict):
        raise InputError(str(path), "<root>", "must be a JSON object")
    for key, kind in SUMMARY_TYPES.items():
        if key not in summary:
            if complete or key in ("steps", "final"):
                raise InputError(str(path), key, "missing key")
            continue
        if isinstance(summary[key], bool) or not isinstance(summary[key], kind):
            raise InputError(str(path), key, f"has the wrong type (got {summary[key]!r:.40})")
    if "label" in summary and summary["label"] != path.parent.name:
        raise InputError(str(path), "label", f"is {summary['label']!r} but the file is in {path.parent.name}/")
    if "config" in summary:
        summary["config"] = with_defaults(summary["config"])
    return summary


def read_summaries(out: Path, complete: bool = False) -> dict[str, dict[str, Any]]:
    """Every finished job's summary in ``out``, by label (``complete`` as in ``read_summary``)."""
    return {path.parent.name: read_summary(path, complete) for path in sorted(out.glob("*/summary.json"))}


def config_difference(stored: dict[str, Any], cfg: TrainConfig) -> str | None:
    """The first field of ``cfg`` but ``steps`` whose value ``stored`` (a configuration read from JSON) does not
    hold, as ``"FIELD (THERE there, HERE here)"``; None when every one matches (a field ``stored`` lacks holds its
    default there, ``with_defaults``)."""
    stored = with_defaults(stored)
    for key, value in dataclasses.asdict(cfg).items():
        if key != "steps" and stored.get(key) != value:
            return f"{key} ({stored.get(key)!r} there, {value!r} here)"
    return None


def is_finished(summary: dict[str, Any] | None, cfg: TrainConfig) -> bool:
    """Whether ``summary`` is of a run of exactly ``cfg`` (its stored configuration equal field for field, so a
    run of an older recipe is not taken for one of the current recipe) finished by the current code (every metric
    of ``TRAINING_METRICS`` present)."""
    return (summary is not None and summary["steps"] == cfg.steps
            and config_difference(summary.get("config", {}), cfg) is None
            and set(TRAINING_METRICS) <= set(summary["final"]))


def strongest_baseline(summaries: dict[str, dict[str, Any]], base: TrainConfig) -> str | None:
    """The baseline with the highest mean over ``SEEDS`` of the final M23 reward (the objective the methods are
    trained on) on ``ALPHA_FAMILY`` at ``ALPHA`` (ties: the first in ``METHODS`` order), once every one of those
    runs is finished with the configuration ``base`` gives it; else None."""
    means = {}
    for method in BASELINES:
        jobs = [ExperimentJob(ALPHA_FAMILY, method, ALPHA, s) for s in SEEDS]
        runs = [summaries.get(j.label) for j in jobs]
        if not all(is_finished(r, j.config(base)) for r, j in zip(runs, jobs, strict=True)):
            return None
        means[method] = sum(r["final"]["spatial_reward"] for r in runs) / len(runs)  # type: ignore[index]
    return max(BASELINES, key=lambda m: means[m])
