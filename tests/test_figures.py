"""The report's figure helpers: every UAV's path from a trace, and the palette PNG the figures are saved as."""

import io

import numpy as np
from PIL import Image

from sagin_bench.figures import PNG_COLOURS, fleet_cells, palette_png


def test_fleet_cells_keeps_every_uav_and_reads_an_older_uav0_trace() -> None:
    cells = np.arange(5 * 3 * 2).reshape(5, 3, 2)
    assert fleet_cells({"uav_cells": cells.tolist(), "uav0_cells": cells[:, 0].tolist()}).shape == (5, 3, 2)
    older = fleet_cells({"uav0_cells": cells[:, 0].tolist()})
    assert older.shape == (5, 1, 2) and np.array_equal(older[:, 0], cells[:, 0])


def test_palette_png_is_a_deterministic_palette_image_of_the_same_size() -> None:
    rng = np.random.default_rng(0)
    rgba = (rng.random((40, 60, 4)) * 255).astype(np.uint8)
    source = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(source, format="PNG")
    out = palette_png(source.getvalue())
    image = Image.open(io.BytesIO(out))
    assert image.mode == "P" and image.size == (60, 40) and len(image.getcolors(4096)) <= PNG_COLOURS
    assert palette_png(source.getvalue()) == out


def test_a_trace_keeps_every_uavs_cells() -> None:
    from sagin_bench.evaluate import evaluate
    from sagin_bench.results import trace_of
    from sagin_bench.scenario import load_scenario
    from solvers.heuristics import HoverSolver
    sc = load_scenario("paper", 0)
    plan = HoverSolver().solve(sc, 0, "quick").plan
    trace = trace_of(plan, evaluate(sc, plan))
    assert fleet_cells(trace).shape == (plan.num_slots + 1, sc.num_uavs, 2)             # N+1 waypoints
    assert np.array_equal(fleet_cells(trace)[:, 0], np.asarray(trace["uav0_cells"]))
