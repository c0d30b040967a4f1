"""The oracles' timing benchmark (benchmarks/oracle_speed.py): its CPU breakdown times a part and puts it back."""

import numpy as np
import pytest
import scipy.sparse as sps

import solvers.schedule
from benchmarks.oracle_speed import PARTS, cpu_parts
from solvers.schedule import ScheduleOptions


def wrapped() -> dict:
    """Every function ``PARTS`` wraps, as its owner holds it (None where it is inherited)."""
    return {(id(owner), name): vars(owner).get(name) for targets in PARTS.values() for owner, name in targets}


def test_cpu_parts_times_the_part_called_and_puts_every_function_back() -> None:
    before, totals = wrapped(), {}
    with cpu_parts(totals):
        assert solvers.schedule._highs is not before[(id(solvers.schedule), "_highs")]
        x, hit = solvers.schedule._highs(np.ones(1), sps.csr_matrix(np.ones((1, 1))), np.ones(1), np.full(1, np.inf),
                                         np.zeros(1), np.full(1, 10.0), None, ScheduleOptions(), 10.0, None)
    assert x is not None and x[0] == pytest.approx(1.0) and not hit
    assert set(totals) == {"highs"} and totals["highs"] >= 0.0
    assert wrapped() == before
