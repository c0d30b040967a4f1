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


def test_a_size_sweeps_on_a_two_node_cluster_and_a_stuck_job_times_out(two_node_cluster, tmp_path) -> None:
    """The two jobs run at once, one on each node's CPU; the heuristic's record is complete; a job past
    --job-timeout is cancelled (its worker killed) and recorded as failed, and the sweep goes on. The timeout
    counts from a job's submission, a fresh Ray worker's start and the record's bound included: over 12 s for hover
    on the loaded 2-core machine, and past 40 s with one training job beside the suite (a clean-clone run of this
    stop), hence 90 s."""
    cluster, pids = two_node_cluster
    began = time.monotonic()
    assert run_main(["--scenario", str(member_path(4)), "--instances", "0", "--seeds", "0", "--solvers",
                     "hover,hang", "--budget", "smoke", "--executor", "ray", "--job-timeout", "90",
                     "--traces", "none", "--out", str(tmp_path / "r")]) == 0
    assert ray.cluster_resources()["CPU"] == 2
    df = ResultStore(tmp_path / "r").load().set_index("solver")
    assert set(df.index) == {"hover", "hang"} and set(df["family"]) == {"scale_j4"}
    assert df.loc["hover", "status"] == "ok" and df.loc["hover", "epb_lower_bound_j"] > 0
    assert df.loc["hang", "status"] == "failed"
    assert df.loc["hang", "error"].startswith("timed out after 90 s (--job-timeout)")
    assert 90 <= df.loc["hang", "wall_time_s"] < time.monotonic() - began
    hung = [int(p.name) for p in pids.iterdir()]
    assert len(hung) == 1 and hung[0] != os.getpid()
    deadline = time.monotonic() + 30
    while _alive(hung[0]) and time.monotonic() < deadline:     # the cancelled task's worker process is killed
        time.sleep(0.2)
    assert not _alive(hung[0])
