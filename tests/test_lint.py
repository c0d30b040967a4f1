"""The code base stays lint-clean (ruff, from the dev extra, configured in pyproject.toml)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUFF = Path(sys.executable).parent / "ruff"


def test_ruff_is_clean() -> None:
    proc = subprocess.run([str(RUFF), "check", "sagin_bench", "solvers", "agents", "tests", "benchmarks", "examples"],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
