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


def test_a_one_panel_profile_keeps_its_whole_key_inside_the_figure(monkeypatch, tmp_path) -> None:
    """The family pages' profile is one panel (7 in): its key of 9 solvers, each named with its solver family,
    wraps into as many rows as it needs instead of running past the figure's edges (issue 37)."""
    import pandas as pd

    import sagin_bench.figures as figures

    kinds = {f"solver_{i}_greedy": ("model-based", "marl", "heuristic")[i % 3] for i in range(9)}
    taus = np.linspace(1.0, 2.0, 11)
    profile = pd.DataFrame([np.clip(taus - 1 - 0.05 * i, 0, 1) for i in range(9)], index=list(kinds), columns=taus)
    kept = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, path, dpi: kept.update(fig=fig, dpi=dpi))
    figures.plot_profiles({"paper": profile}, kinds, {"paper": 20}, tmp_path / "profile.png")
    fig = kept["fig"]
    fig.canvas.draw()
    box, key = fig.bbox, fig.legends[0].get_window_extent()
    assert len(fig.legends[0].get_texts()) == 9
    assert box.x0 <= key.x0 and key.x1 <= box.x1 and box.y0 <= key.y0 and key.y1 <= box.y1, (key, box)


def _family_figures(monkeypatch, tmp_path, family: str) -> dict:
    """The figures ``plot_family`` draws for ``family`` instance 0 from two hover traces, by file name."""
    import sagin_bench.figures as figures
    from sagin_bench.evaluate import evaluate
    from sagin_bench.results import trace_of
    from sagin_bench.scenario import load_scenario
    from solvers.heuristics import HoverSolver

    sc = load_scenario(family, 0)
    plan = HoverSolver().solve(sc, 0, "quick").plan
    trace = trace_of(plan, evaluate(sc, plan))
    kept = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, path, dpi: kept.update({path.name: fig}))
    figures.plot_family(sc, family, 0, {"hover": trace, "hover_again": trace},
                        {"hover": "heuristic", "hover_again": "model-based"}, tmp_path)
    return kept


def test_coincident_cdfs_stay_visible_and_votes_are_whole_gt_indices(monkeypatch, tmp_path) -> None:
    """Two solvers with the same trace: the later CDF line runs inside the earlier one (thinner), the vote
    panels tick whole GT indices only, and no_ris's RIS figure says its phases have no effect (issue 37)."""
    figs = _family_figures(monkeypatch, tmp_path, "no_ris")
    for name in ("cdf_energy.png", "cdf_throughput.png"):
        first, second = figs[name].axes[0].get_lines()
        assert first.get_linewidth() > second.get_linewidth()
    for ax in figs["votes.png"].axes:
        assert all(float(t).is_integer() for t in ax.get_yticks())
    assert "a_RIS = 0" in figs["ris_phases.png"].get_suptitle()
    assert "antenna is fixed" not in figs["ma.png"].get_suptitle()


def test_a_profile_panel_says_which_solver_families_have_no_curve(monkeypatch, tmp_path) -> None:
    """A solver family none of whose solvers comes within the grid's largest tau draws no line; its panel's
    title says so instead of leaving the reader to wonder (issue 37)."""
    import pandas as pd

    import sagin_bench.figures as figures

    taus = np.linspace(1.0, 2.0, 11)
    profile = pd.DataFrame([np.ones(11), np.zeros(11)], index=["oracle", "never"], columns=taus)
    kept = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, path, dpi: kept.update(fig=fig))
    figures.plot_profiles({"swarm": profile}, {"oracle": "model-based", "never": "heuristic"}, {"swarm": 10},
                          tmp_path / "profile.png")
    title = kept["fig"].axes[0].get_title()
    assert "no curve: no heuristic solver within τ = 2" in title and "MARL" not in title
