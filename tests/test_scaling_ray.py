"""The scaling sweep's executor (issue 27): ``--executor ray`` on a local two-node Ray cluster (a head and a worker
that joins it, as ``ray start --head`` and ``ray start --address`` make on several machines), at the smallest size.
Skipped only when ray is not importable."""

from __future__ import annotations

import os
import time

import pytest

from sagin_bench.results import ResultStore
from sagin_bench.run import main as run_main
from sagin_bench.scenario.scaling import member_path

from .test_runner_limits import _alive, hanging_solver  # noqa: F401 - the fixture

ray = pytest.importorskip("ray")
cluster_utils = pytest.importorskip("ray.cluster_utils")


@pytest.fixture
def two_node_cluster(monkeypatch, hanging_solver):  # noqa: F811 - the fixture imported above
    """A head of one CPU and a worker of one CPU joining it; ``RAY_ADDRESS`` names the head, as on a real cluster."""
    ray.shutdown()                                   # a local Ray another test started in this process
    cluster = cluster_utils.Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False},
                                    enable_token_auth=False)
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    monkeypatch.setenv("RAY_ADDRESS", cluster.address)
    yield cluster, hanging_solver
    ray.shutdown()
    cluster.shutdown()


STUCK_TIMEOUT_S = 30
"""--job-timeout of the stuck jobs' sweep: it counts from submission, a fresh Ray worker's start included (several
seconds on the loaded 2-core machine), so the hanging solver has started and written its pid when it fires. The
heuristic's sweep keeps the default timeout: its job and the record's bound took past 40 s under load."""


def test_a_size_sweeps_on_a_two_node_cluster_and_a_stuck_job_times_out(two_node_cluster, tmp_path) -> None:
    """A heuristic's record is complete on the two-node cluster. Two stuck jobs, one on each node's CPU, are each
    cancelled at --job-timeout (the workers that started are killed) and recorded as failed: the sweep goes on past
    the first. Under heavy load Ray may not have started the second worker when its timeout fires (seen at load 6)."""
    cluster, pids = two_node_cluster
    common = ["--scenario", str(member_path(4)), "--instances", "0", "--budget", "smoke", "--executor", "ray",
              "--traces", "none"]
    assert run_main([*common, "--seeds", "0", "--solvers", "hover", "--out", str(tmp_path / "r")]) == 0
    assert ray.cluster_resources()["CPU"] == 2
    began = time.monotonic()
    assert run_main([*common, "--seeds", "0,1", "--solvers", "hang", "--job-timeout", str(STUCK_TIMEOUT_S),
                     "--out", str(tmp_path / "r")]) == 0
    df = ResultStore(tmp_path / "r").load().set_index(["solver", "seed"])
    assert set(df.index) == {("hover", 0), ("hang", 0), ("hang", 1)} and set(df["family"]) == {"scale_j4"}
    assert df.loc[("hover", 0), "status"] == "ok" and df.loc[("hover", 0), "epb_lower_bound_j"] > 0
    hang = df.loc["hang"]
    assert (hang["status"] == "failed").all()
    assert hang["error"].str.startswith(f"timed out after {STUCK_TIMEOUT_S} s (--job-timeout)").all()
    assert ((hang["wall_time_s"] >= STUCK_TIMEOUT_S) & (hang["wall_time_s"] < time.monotonic() - began)).all()
    hung = [int(p.name) for p in pids.iterdir()]        # a worker that Ray had not started by the timeout has no pid
    assert 1 <= len(hung) <= 2 and os.getpid() not in hung
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in hung) and time.monotonic() < deadline:   # the cancelled tasks' workers die
        time.sleep(0.2)
    assert not any(_alive(pid) for pid in hung)
