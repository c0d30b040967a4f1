"""benchmarks/results_time.py replays make results' sweeps from recorded job times: the protocol's job counts
(20 test instances, 20 validation ones, unseeded solvers once), the queue order and the SCA-stage wait dropped."""

import pandas as pd
import pytest

from benchmarks.results_time import estimate, makespan
from tests.synthetic_records import record


def test_makespan_gives_each_job_to_the_first_free_worker() -> None:
    assert makespan([20, 10, 10], 2) == 20
    assert makespan([10, 10, 20], 2) == 30            # queue order matters: the long job last finishes late
    assert makespan([5, 5, 5], 1) == 15


def test_the_replay_counts_the_protocols_jobs_and_drops_the_stage_wait() -> None:
    # nlp_oracle 60 s, sca_oracle 50 s of which 49.9 s waiting on nlp_oracle's SCA stage, hover and tour 1 s
    rows = []
    for i in range(5):
        rows += [record("nlp_oracle", i, wall_time_s=60.0, solver_family="model-based"),
                 record("sca_oracle", i, wall_time_s=50.0, solver_sca_stage_wait_s=49.9, solver_family="model-based")]
        rows += [record(s, i, seed, wall_time_s=1.0) for s in ("hover", "tour") for seed in range(3)]


    out = estimate(pd.DataFrame(rows), workers=2, sweep_overhead_s=0.0, report_s=0.0)
    sweeps = {r["split"]: r for r in out["sweeps"]}
    # test: 20 instances x (nlp_oracle, sca_oracle, hover once, tour x 3) = 120 jobs, 20 x 64.1 s of work; the
    # 20 nlp_oracle jobs first (600 s per worker), then 82 s of short jobs shared by the two
    assert sweeps["test"]["jobs"] == 120
    assert sweeps["test"]["worker_min"] == pytest.approx(20 * 64.1 / 60, abs=0.05)
    assert sweeps["test"]["min"] == pytest.approx(641 / 60, abs=0.05)
    # validation: the heuristics only (no learned solver here), 20 instances x 4 jobs of 1 s on two workers
    assert sweeps["validation"]["jobs"] == 80 and sweeps["validation"]["min"] == pytest.approx(40 / 60, abs=0.05)
