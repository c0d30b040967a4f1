"""The TorchRL policy package (examples/my_torchrl_policy) on PYTHONPATH, nothing installed: the runner finds it
through its entry point (a dist-info written from the example's pyproject) and scores its plan like any solver's."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "my_torchrl_policy"


def test_the_policy_package_scores_through_the_runner(tmp_path: Path) -> None:
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    points = project["entry-points"]["sagin_bench.solvers"]
    info = tmp_path / "site" / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    (info / "entry_points.txt").write_text("[sagin_bench.solvers]\n" + "".join(f"{k} = {v}\n"
                                                                               for k, v in points.items()))
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(EXAMPLE), str(ROOT)])}
    done = subprocess.run([sys.executable, "-m", "sagin_bench.run", "-q", "--scenario", "paper", "--solvers",
                           "my_torchrl_policy", "--instances", "0", "--seeds", "0-1", "--budget", "smoke", "--jobs",
                           "1", "--traces", "none", "--out", str(tmp_path / "out")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "my_torchrl_policy" in done.stdout                                # a row of the run's table
    rows = pd.read_parquet(tmp_path / "out" / "records.parquet")
    assert len(rows) == 1 and rows["status"].eq("ok").all()                  # seeded = False: one run
    assert rows["solver_family"].eq("marl").all() and rows["other_constraints_met"].all()
    assert (rows["energy_per_bit_j"] > 0).all() and rows["notes"].str.contains("untrained").all()
