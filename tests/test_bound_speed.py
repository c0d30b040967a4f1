"""The bound's timing benchmark over the scaling series (benchmarks/bound_speed.py): what it times and refuses."""

import subprocess
import sys

from benchmarks.bound_speed import time_size
from sagin_bench.bound import energy_per_bit_bound
from sagin_bench.scenario import load_scenario
from sagin_bench.scenario.cells import split_into_cells
from sagin_bench.scenario.scaling import member_path


def test_times_the_bound_of_each_instance():
    row = time_size(4, 2)
    assert row["family"] == "scale_j4" and len(row["seconds"]) == 2 and row["max_s"] == max(row["seconds"]) > 0
    for instance, value in enumerate(row["energy_per_bit_j"]):
        assert value == energy_per_bit_bound(load_scenario(str(member_path(4)), instance)).energy_per_bit_j
    assert row["energy_per_bit_j"][0] != row["energy_per_bit_j"][1]
    assert row["demands_meetable"] == [True, True]  # J = 4: the bound's demand headroom 1.66-1.71 (docs/scenarios.md)
    assert all(1.0 < h < 2.0 for h in row["demand_headroom"]) and row["cpu_s"][0] > 0
    assert row["least_relative_shortfall"] == [0.0, 0.0]   # demands meetable: nothing need fall short
    assert row["shortfall_max_s"] == max(row["shortfall_seconds"]) > 0 and row["shortfall_cpu_s"][0] > 0


def test_refuses_a_size_outside_the_series():
    done = subprocess.run([sys.executable, "benchmarks/bound_speed.py", "--sizes", "4,5", "--json"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "--sizes: [5] are not sizes of the series" in done.stderr
    assert "Traceback" not in done.stderr


def test_times_the_cell_aware_bound_on_split_instances():
    row = time_size(8, 1, uavs_per_cell=4)
    assert row["cells"] == 2
    split = split_into_cells(load_scenario(str(member_path(8)), 0), 2)
    assert row["energy_per_bit_j"] == [energy_per_bit_bound(split).energy_per_bit_j]
