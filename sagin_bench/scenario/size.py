"""How much memory and time one job on an instance needs, estimated from its sizes, and the largest job accepted.

The per-key maxima of ``model`` (``MAX_UAVS``, ``MAX_GTS``, ...) guard each key against typos; what decides whether
an instance runs is the product of its sizes, so a family or scenario file whose estimated job exceeds
``MAX_JOB_BYTES`` or ``MAX_JOB_SECONDS`` is refused when it is read, with the estimate in the message.

The estimate is of the costliest registered solver, the oracles (SCA in CVXPY + Clarabel, then IPOPT), at the
``quick`` budget; the heuristics and the learned policies' rollouts need a fraction of it. Fitted to peak RSS and
wall times measured on this project's 2-core machine under load (docs/formats.md, "Sizes"):

- memory: ``BASE_BYTES`` + ``BYTES_PER_RIS_TERM`` x N J M + ``BYTES_PER_LINK_TERM`` x N J K Q (``sca_oracle``'s
  peak RSS: ``deep_urban``, N J M = 2.6 M and N J K Q = 0.10 M terms, 0.95 GB; ``swarm``, 0.82 M and 0.69 M,
  2.3 GB; 64 UAVs, 64 GTs, 200 slots, 32 x 32 RIS, 16 MA positions, 13 M and 13 M: past 21.9 GB, killed);
- time: ``NLP_FACTOR`` x (``BASE_SECONDS`` + ``SECONDS_PER_SUBPROBLEM_TERM`` x N J^2 K): an SCA subproblem couples
  every UAV of a slot in each rate row, so its cost grows about as J^2 (``swarm``: 2.46 M terms, 231-378 s for
  ``sca_oracle`` and 281 s for ``nlp_oracle`` measured).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ScenarioError

BASE_BYTES = 450e6
"""A job's process before the instance's arrays: Python, torch, CVXPY, CasADi."""
BYTES_PER_RIS_TERM = 190.0
"""Per slot x UAV x RIS element (the oracles' linearised cascaded channels)."""
BYTES_PER_LINK_TERM = 2500.0
"""Per slot x UAV x GT x MA position (the oracles' rate rows and the evaluator's link tensors)."""
BASE_SECONDS = 80.0
"""The oracles' fixed cost (the starts, the schedule MILP, problem construction)."""
SECONDS_PER_SUBPROBLEM_TERM = 1.6e-4
"""Per slot x UAV^2 x GT of the SCA's subproblems at the quick budget."""
NLP_FACTOR = 1.25
"""``nlp_oracle`` runs the SCA, then IPOPT from its answer (281 / 231 s on ``swarm``)."""
MAX_JOB_BYTES = 4 * 2**30
"""Largest estimated job memory accepted (4 GiB): two jobs at a time (``--jobs 2``) fit in 8 GiB."""
SECONDS_PER_SHARE_PAIR = 2.3e-9
"""Seconds per (K N)^2 of every other solver's job, whose cost is mostly the certified bound's LP over K x N time
shares (``sagin_bench.bound``, computed in each job's worker): 6.0 s at J = 128, K N = 51 200 (the committed scaling
records' slowest ``hover`` job); 164 s at K N = 153 600 (N = 300), measured at 29 % of a core under load."""
MAX_JOB_SECONDS = 900.0
"""Largest estimated job time accepted: half the quick budget's job timeout (1800 s), room for a loaded machine."""


@dataclass(frozen=True)
class JobSize:
    """Estimated peak memory (bytes) and wall time (seconds) of one job of the costliest solver."""

    memory_bytes: float
    seconds: float
    other_seconds: float = 0.0
    """Estimated wall time of the other solvers' jobs (heuristics, learned policies), s: ``SECONDS_PER_SHARE_PAIR``
    x (K N)^2."""

    def text(self) -> str:
        """``about 2.5 GB and 550 s``."""
        return f"about {self.memory_bytes / 1e9:.3g} GB and {self.seconds:.3g} s"


def job_size(uavs: int, gts: int, slots: int, ris_elements: int, ma_positions: int) -> JobSize:
    """``JobSize`` of an instance with J = ``uavs``, K = ``gts``, N = ``slots``, M = ``ris_elements`` and
    Q = ``ma_positions`` (see the module docstring for the fit)."""
    nj = float(slots) * float(uavs)
    memory = BASE_BYTES + BYTES_PER_RIS_TERM * nj * ris_elements + BYTES_PER_LINK_TERM * nj * gts * ma_positions
    seconds = NLP_FACTOR * (BASE_SECONDS + SECONDS_PER_SUBPROBLEM_TERM * nj * uavs * gts)
    return JobSize(memory, seconds, SECONDS_PER_SHARE_PAIR * (float(gts) * float(slots)) ** 2)


def check_job_size(size: JobSize, source: str, key: str, cap: str = "family") -> None:
    """Refuse an instance whose estimated job exceeds ``MAX_JOB_BYTES`` or ``MAX_JOB_SECONDS`` (a
    ``ScenarioError`` naming ``key``, the sizes' table, with the estimate). With ``cap`` ``oracles`` (a family's
    ``job_size_cap``) only the other solvers' time is checked here: the oracles refuse their own jobs."""
    if cap == "family" and (size.memory_bytes > MAX_JOB_BYTES or size.seconds > MAX_JOB_SECONDS):
        raise ScenarioError(source, key, f"one job would need {size.text()} (estimate for the oracles), more than "
                            f"the {MAX_JOB_BYTES / 1e9:.3g} GB and {MAX_JOB_SECONDS:g} s accepted: fewer UAVs, GTs, "
                            "slots, RIS elements or MA positions (docs/formats.md, Sizes)")
    if size.other_seconds > MAX_JOB_SECONDS:
        raise ScenarioError(source, key, f"even a heuristic's job would need about {size.other_seconds:.3g} s, more "
                            f"than the {MAX_JOB_SECONDS:g} s accepted for every solver: fewer GTs or slots "
                            "(docs/formats.md, Sizes)")
