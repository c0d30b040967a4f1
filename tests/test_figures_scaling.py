"""The scaling study's quality figure marks sizes where only some runs finished (issue 37)."""

import pandas as pd


def test_quality_names_how_many_runs_finished_where_some_failed(monkeypatch, tmp_path) -> None:
    import sagin_bench.scaling_report as scaling_report

    agg = pd.DataFrame({"solver": ["sca_oracle"] * 3, "uavs": [4, 16, 32], "solver_family": ["model-based"] * 3,
                        "failed": [0, 2, 6], "runs": [6, 6, 6], "shortfall_mean": [0.0, 0.42, float("nan")],
                        "feasible_share": [1.0, 0.0, float("nan")]})
    kept = {}
    monkeypatch.setattr(scaling_report, "save_figure", lambda fig, path, dpi: kept.update(fig=fig))
    scaling_report.plot_quality(agg, tmp_path / "quality.png")
    texts = [t.get_text() for t in kept["fig"].axes[0].texts]
    assert "4 of 6 runs finished" in texts and not any("0 of 6" in t or "6 of 6" in t for t in texts)
