"""The worked example of an external solver package (examples/my_solver) installed as a user would (pip, into a
temporary folder), found by the runner through its entry point, and its plans scored."""

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "my_solver"


def test_the_entry_point_name_is_the_solver_name() -> None:
    sys.path.insert(0, str(EXAMPLE))
    try:
        import sagin_my_solver
    finally:
        sys.path.remove(str(EXAMPLE))
    points = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]["entry-points"]["sagin_bench.solvers"]
    for name, target in points.items():
        module, _, cls = target.partition(":")
        assert module == "sagin_my_solver" and getattr(sagin_my_solver, cls).name == name


def test_the_installed_example_runs_beside_the_shipped_solvers(tmp_path: Path) -> None:
    source, site, out = tmp_path / "src", tmp_path / "site", tmp_path / "out"
    shutil.copytree(EXAMPLE, source)                          # pip's build leaves files next to the sources
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(site), str(source)], check=True, capture_output=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)]), "OMP_NUM_THREADS": "1"}

    def run(*args: str) -> str:
        done = subprocess.run([sys.executable, "-m", "sagin_bench.run", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        return done.stdout

    listed = [line.split() for line in run("--list-solvers").splitlines()]
    assert ["split_hover", "heuristic", "centralised", "sagin_my_solver:SplitHoverSolver", "(sagin-my-solver",
            "0.1.0)"] in listed
    summary = run("--scenario", "paper", "--solvers", "split_hover,hover", "--instances", "0-1", "--seeds", "0-1",
                  "--budget", "smoke", "--jobs", "1", "--out", str(out))
    assert "split_hover" in summary
    df = pd.read_parquet(out / "records.parquet")
    mine = df[df["solver"] == "split_hover"]
    assert len(mine) == 2 and set(mine["seed"]) == {0}        # seeded = False: one run per instance
    assert (mine["status"] == "ok").all() and mine["other_constraints_met"].all()
    assert (mine["solver_family"] == "heuristic").all() and (mine["energy_per_bit_j"] > 0).all()
