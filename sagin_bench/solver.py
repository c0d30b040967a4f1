"""The Solver protocol shared by every family, and the registry that finds solvers through entry points.

A solver turns a scenario instance, a seed and a budget into a sagin-plan/1 ``Plan`` plus ``SolveInfo``.
It never scores itself: the runner hands the plan to ``sagin_bench.evaluate``. The core knows no solver
by name; ``available_solvers`` reads the entry-point group ``sagin_bench.solvers``, so a user's package
adds a solver by declaring, in its own pyproject.toml::

    [project.entry-points."sagin_bench.solvers"]
    my_solver = "my_package.module:MySolver"

where ``MySolver()`` builds an object satisfying ``Solver``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Literal, Protocol, runtime_checkable

from .errors import InputError
from .plan import Plan
from .scenario import Scenario

ENTRY_POINT_GROUP = "sagin_bench.solvers"

WORK_DIR_ENV = "SAGIN_BENCH_WORK_DIR"
"""The environment variable naming a folder where a solver may keep work that a later job of the same run can
reuse (e.g. a shared optimisation stage). The runner sets it to ``OUT/.work`` unless it is set already; unset, a
solver keeps such work in its own process only."""
BUDGETS: tuple[str, ...] = ("smoke", "quick", "full")
"""``smoke``: the least work that still runs a solver end to end (tests, CI); ``quick``: the tables' default;
``full``: a solver's best effort. Solvers without a notion of effort treat all three alike."""
Budget = Literal["smoke", "quick", "full"]
Information = Literal["centralised", "decentralised"]
SolverFamily = Literal["model-based", "marl", "heuristic"]
SOLVER_FAMILIES: tuple[str, ...] = ("model-based", "marl", "heuristic")
"""The solver families the tables compare: optimisation on the known model, multi-agent RL, hand-written rules."""
UNKNOWN_FAMILY = "unknown"
"""The ``solver_family`` of a solver that declares none."""


@dataclass(frozen=True)
class SolveInfo:
    """What a solver reports about one solve (never a score: the evaluator makes those)."""

    status: str = "ok"
    """``ok``, or a solver-specific word such as ``max_iterations`` or ``infeasible_subproblem``."""
    wall_time_s: float | None = None
    """Seconds the solver itself spent (the runner also times solve plus scoring)."""
    iterations: int | None = None
    """Iterations, episodes or steps the solver ran, where that is meaningful."""
    notes: str = ""
    """Free text: what the solver did, warnings."""
    extra: dict[str, float | int | str] = field(default_factory=dict)
    """Solver-specific figures (e.g. a relaxed objective), recorded beside the evaluator's score."""


@dataclass(frozen=True)
class SolveResult:
    """A plan and its solve info."""

    plan: Plan
    info: SolveInfo


@runtime_checkable
class Solver(Protocol):
    """Anything with a name, a declared information need and a ``solve`` method."""

    name: str
    """Registry name (the entry point's name)."""
    information: Information
    """``centralised``: plans with every UAV's and GT's state; ``decentralised``: each UAV acts on its own
    observation and its neighbours' messages."""

    # Optional: ``seeded = False`` on a solver that ignores its seed; the runner then runs one seed per instance.
    # Optional: ``queue_priority: int`` (default 0), where the runner queues the solver's jobs: higher first
    # (``sagin_bench.run.queue_order``). ``nlp_oracle`` (the longest job) is 2; ``sca_oracle`` is -1: its work is
    # the first stage of ``nlp_oracle``, which stores it in the sweep's work folder, so queued last it reads it
    # instead of holding a worker idle while it waits for it. A scheduling hint only: records do not depend on it.
    # Optional: ``family: SolverFamily`` (one of ``SOLVER_FAMILIES``), recorded as column ``solver_family``;
    # the tables compare the best solver of each family.
    # Optional: ``min_cells: int`` (default 1): the runner leaves the solver out of its default selection (no
    # ``--solvers``) on a family of fewer M25 cells; ``cell_oracle`` is 2 (on one cell it is ``sca_oracle``).
    # Optional: a classmethod ``plays_family(family: str) -> bool``: the runner's default selection leaves the solver
    # out where it says False (a learned solver without a committed policy for the family).

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """Plan one episode of ``scenario``; deterministic given ``seed`` and ``budget``."""
        ...


def solver_family(solver: object) -> str:
    """The family a solver (object or class) declares, or ``UNKNOWN_FAMILY``."""
    family = getattr(solver, "family", UNKNOWN_FAMILY)
    return family if family in SOLVER_FAMILIES else UNKNOWN_FAMILY


def _registered_class(name: str) -> object | None:
    """The registered solver ``name``'s class (nothing is built), or None when no such solver is registered or it
    cannot be imported."""
    ep = _entry_points().get(name)
    if ep is None:
        return None
    try:
        return ep.load()
    except Exception:  # noqa: BLE001 - a broken plug-in declares nothing; its own jobs report the error
        return None


def registered_family(name: str) -> str:
    """The family the registered solver ``name`` declares (read from its class), or ``UNKNOWN_FAMILY`` when no such
    solver is registered or it cannot be imported."""
    cls = _registered_class(name)
    return UNKNOWN_FAMILY if cls is None else solver_family(cls)


def registered_min_cells(name: str) -> int:
    """The fewest M25 cells an instance needs for the registered solver ``name`` to be run by default (its class's
    ``min_cells``; 1 when it declares none or cannot be imported)."""
    value = getattr(_registered_class(name), "min_cells", 1)
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 1 else 1


def registered_plays(name: str, family: str) -> bool:
    """Whether the registered solver ``name`` plays ``family`` by its class's optional ``plays_family`` classmethod
    (True when it declares none or cannot be imported: its own jobs then report what is wrong)."""
    plays = getattr(_registered_class(name), "plays_family", None)
    return bool(plays(family)) if callable(plays) else True


class SolverError(InputError):
    """An unknown solver name, or an entry point that does not build a ``Solver``."""


def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_solvers() -> list[str]:
    """Names of every registered solver, sorted."""
    return sorted(_entry_points())


def load_solver(name: str) -> Solver:
    """Build the registered solver ``name``."""
    eps = _entry_points()
    if name not in eps:
        raise SolverError("--solvers", name, f"unknown solver; registered: {', '.join(sorted(eps)) or 'none'}")
    solver = eps[name].load()()
    if not isinstance(solver, Solver) or solver.name != name:
        raise SolverError(eps[name].value, name, "the entry point does not build a Solver with this name")
    return solver
