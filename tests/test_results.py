"""Statistics of the records: bootstrap intervals, relative shortfall, the feasibility-first ranking, the
per-(family, solver) aggregation and the provenance check."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from sagin_bench.evaluate import relative_shortfall
from sagin_bench.results import (
    ProvenanceError,
    ResultStore,
    aggregate,
    bootstrap_ci,
    check_provenance,
    feasibility_first_key,
    is_clean_commit,
    record_commits,
    run_key,
)
from tests.synthetic_records import CLEAN, failed, frame, record


def test_bootstrap_ci_brackets_the_mean_and_shrinks_with_n() -> None:
    rng = np.random.default_rng(0)
    small, large = rng.normal(10, 2, 8), rng.normal(10, 2, 200)
    lo_s, hi_s = bootstrap_ci(small)
    lo_l, hi_l = bootstrap_ci(large)
    assert lo_s < small.mean() < hi_s and lo_l < large.mean() < hi_l
    assert (hi_l - lo_l) < (hi_s - lo_s)
    # a normal sample of 200: the interval is about mean +- 1.96 * s / sqrt(n)
    assert hi_l - lo_l == pytest.approx(2 * 1.96 * large.std(ddof=1) / math.sqrt(200), rel=0.15)
    assert bootstrap_ci(small) == bootstrap_ci(small)          # seeded


def test_bootstrap_ci_edge_cases() -> None:
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([3.0])))
    assert bootstrap_ci(np.array([2.0, 2.0, 2.0])) == (2.0, 2.0)
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([1.0, math.nan, 2.0])))


def test_relative_shortfall_by_hand() -> None:
    # GT 0 gets 3 of 4 bits (1/4 short), GT 1 more than its 2 (0), GT 2 nothing of 5 (1), GT 3 asks for nothing
    assert relative_shortfall([3.0, 9.0, 0.0, 0.0], [4.0, 2.0, 5.0, 0.0]) == pytest.approx((0.25 + 0 + 1 + 0) / 4)
    assert relative_shortfall([4.0, 2.0], [4.0, 2.0]) == 0.0


def test_run_key_ranks_one_plan_by_c2_then_its_relative_shortfall_then_energy() -> None:
    demand = [4.0, 2.0]
    assert run_key([4.0, 2.0], demand, 3e-5) == (-1.0, 0.0, 3e-5)
    assert run_key([3.0, 2.5], demand, 1e-6) == (0.0, pytest.approx(0.125), 1e-6)      # (1/4 + 0) / 2
    assert run_key([0.0, 0.0], demand, math.nan) == (0.0, 1.0, math.inf)

def test_feasibility_first_key_orders_runs_as_deb() -> None:
    feasible_costly = feasibility_first_key(1.0, 0.0, 9e-5)
    feasible_cheap = feasibility_first_key(1.0, 0.0, 1e-5)
    infeasible_close = feasibility_first_key(0.0, 0.01, 1e-6)
    infeasible_far = feasibility_first_key(0.0, 0.5, 1e-7)
    no_bits = feasibility_first_key(0.0, 1.0, math.nan)
    assert sorted([no_bits, infeasible_far, feasible_costly, infeasible_close, feasible_cheap]) == [
        feasible_cheap, feasible_costly, infeasible_close, infeasible_far, no_bits]


def test_aggregate_ranks_feasibility_first() -> None:
    # "cheap" ignores the demands (low energy, large shortfall); "meets" meets them at a high energy per bit;
    # "close" falls a little short; "half" is feasible on one of two instances
    df = frame([record("cheap", i, epb=1e-5, shortfall=0.6) for i in (0, 1)]
               + [record("meets", i, epb=5e-5) for i in (0, 1)]
               + [record("close", i, epb=3e-5, shortfall=0.02) for i in (0, 1)]
               + [record("half", 0, epb=2e-5), record("half", 1, epb=2e-5, shortfall=0.1)])
    agg = aggregate(df)
    assert list(agg["solver"]) == ["meets", "half", "close", "cheap"]
    assert list(agg["rank"]) == [1.0, 2.0, 3.0, 4.0]
    half = agg.set_index("solver").loc["half"]
    assert half["feasible_share"] == 0.5 and half["shortfall_mean"] == pytest.approx(0.05)
    assert half["epb_feasible_mean_j"] == pytest.approx(2e-5) and half["gap_feasible_mean"] == pytest.approx(2.0)


def test_aggregate_averages_seeds_within_an_instance() -> None:
    # instance 0: seeds give 1 and 3 (mean 2); instance 1: 4; so the mean over instances is 3, not 8/3
    df = frame([record("s", 0, 0, epb=1.0), record("s", 0, 1, epb=3.0), record("s", 1, 0, epb=4.0)])
    row = aggregate(df).iloc[0]
    assert row["epb_mean_j"] == 3.0 and row["instances"] == 2 and row["runs"] == 3


def test_failed_runs_count_as_infeasible_and_runs_without_bits_are_counted() -> None:
    df = frame([record("s", 0, epb=1.0), record("s", 1, epb=math.nan, shortfall=1.0), failed("s", 2)])
    row = aggregate(df).iloc[0]
    assert (row["runs"], row["failed"], row["no_bits"], row["instances"]) == (3, 1, 1, 3)
    assert row["feasible_share"] == pytest.approx(1 / 3) and row["shortfall_mean"] == pytest.approx(2 / 3)
    assert row["epb_mean_j"] == 1.0 and math.isnan(row["epb_ci_low_j"])


def test_aggregate_of_only_failed_runs_is_an_unranked_row_with_the_reason() -> None:
    """Issue 15 item 6: a sweep in which every job failed has no metric columns at all."""
    df = frame([failed("a", 0, error="RuntimeError: no trained policy fits"), failed("b", 0)])
    agg = aggregate(df)
    assert list(agg["solver"]) == ["a", "b"] and agg["rank"].isna().all()
    assert agg.set_index("solver").loc["a", "error"] == "RuntimeError: no trained policy fits"
    assert (agg["feasible_share"] == 0).all() and (agg["shortfall_mean"] == 1).all()


def test_policy_labels_and_solver_family_of_old_and_new_records() -> None:
    df = frame([record("learned", solver_family="marl", solver_policy_source="trained_family"),
                record("briefly", solver_family="marl", notes="no committed policy; trained 480 env-steps"),
                record("silent", solver_family="marl", notes="committed policy x.pt"),
                record("hover", solver_family=math.nan)])          # an old record without the column
    agg = aggregate(df).set_index("solver")
    assert agg.loc["learned", "policy"] == "trained on the family" and agg.loc["learned", "policy_trained"]
    assert agg.loc["briefly", "policy"] == "untrained" and not agg.loc["briefly", "policy_trained"]
    assert agg.loc["silent", "policy"] == "unknown" and not agg.loc["silent", "policy_trained"]
    assert agg.loc["hover", "solver_family"] == "heuristic"          # from the registered solver's class
    assert agg.loc["hover", "policy"] == "not learned" and agg.loc["hover", "policy_trained"]


def test_old_records_get_their_shortfall_from_the_shipped_family_only_when_the_hash_matches() -> None:
    from sagin_bench.results import config_hash
    from sagin_bench.scenario import load_scenario

    sc = load_scenario("paper", 0)
    demand = np.asarray(sc.gts.demand_bits)
    bits = demand.copy()
    bits[0] = 0.0                                                   # GT 0 gets nothing
    base = record("hover", family="paper", bits_per_gt=json.dumps(bits.tolist()), c2_relative_shortfall=math.nan)
    good = {**base, "config_hash": config_hash(sc, "hover", "quick")}
    other = {**base, "solver": "tour", "config_hash": "not-this-scenario"}
    agg = aggregate(frame([good, other])).set_index("solver")
    assert agg.loc["hover", "shortfall_mean"] == pytest.approx(1 / sc.num_gts)
    assert math.isnan(agg.loc["tour", "shortfall_mean"])


def test_record_commits_and_the_provenance_check() -> None:
    clean = frame([record("a"), record("b")])
    assert record_commits(clean) == [CLEAN] and check_provenance(clean, "r.parquet") == CLEAN
    assert is_clean_commit(CLEAN) and not is_clean_commit(CLEAN + "-dirty") and not is_clean_commit("unknown")
    other = "f" * 40
    for df, what in ((frame([record("a", git_commit=CLEAN + "-dirty")]), "uncommitted changes"),
                     (frame([record("a"), record("b", git_commit=other)]), "2 commits"),
                     (frame([record("a", git_commit="unknown")]), "no git"),
                     (frame([record("a")]).drop(columns="git_commit"), "no git")):
        with pytest.raises(ProvenanceError, match=what) as err:
            check_provenance(df, "r.parquet")
        assert "\n" not in str(err.value) and str(err.value).startswith("r.parquet: git_commit: ")
        assert "--allow-dirty" in str(err.value)
    assert record_commits(frame([record("a"), record("b", git_commit=other)])) == [CLEAN, other]


def test_prepare_regeneration_keeps_only_records_of_this_commit(tmp_path) -> None:
    from sagin_bench.results import Job, ResultStore, prepare_regeneration

    store = ResultStore(tmp_path)
    store.append([record("a")])
    store.write_trace(Job("f", 0, "a", 0, "quick"), {"x": 1})
    prepare_regeneration(tmp_path, CLEAN)                           # same commit: an interrupted run resumes
    assert len(store.load()) == 1 and store.traces.exists()
    with pytest.raises(SystemExit, match="not one clean commit"):
        prepare_regeneration(tmp_path, "f" * 40 + "-dirty")
    assert len(store.load()) == 1
    prepare_regeneration(tmp_path, "f" * 40)                        # a new commit: start afresh
    assert store.load().empty and not store.previous.exists() and not store.traces.exists()
    prepare_regeneration(tmp_path, "unknown", allow_dirty=True)     # told to: no refusal


def test_records_in_the_old_verdict_names_load_in_the_new_ones_and_give_the_same_tables(tmp_path) -> None:
    """Before the rename, ``feasible`` meant C1, C3-C8 only: the store renames it ``other_constraints_met`` and
    derives ``feasible`` (all of C1-C8); the committed records aggregate the same in either spelling."""
    from pathlib import Path

    import pandas as pd

    from sagin_bench.results import ResultStore, upgrade_columns

    old = frame([record("a", 0, shortfall=0.0), record("a", 1, shortfall=0.3), record("b", 0, feasible=False),
                 failed("b", 1)])
    (tmp_path / "old").mkdir()
    old.to_parquet(tmp_path / "old" / "records.parquet", index=False)
    loaded = ResultStore(tmp_path / "old").load()
    assert "other_constraints_met" in loaded
    assert loaded["other_constraints_met"].tolist()[:3] == [True, True, False]
    assert loaded["feasible"].tolist()[:3] == [True, False, False]          # C2 missed on a/1, C5 broken on b/0
    assert pd.isna(loaded["feasible"].iloc[3]) and pd.isna(loaded["other_constraints_met"].iloc[3])   # failed
    assert upgrade_columns(loaded) is loaded                                  # today's names stay as they are

    committed = ResultStore(Path(__file__).resolve().parent.parent / "results").load()
    as_old = committed.drop(columns="feasible").rename(columns={"other_constraints_met": "feasible"})
    (tmp_path / "committed").mkdir()
    as_old.to_parquet(tmp_path / "committed" / "records.parquet", index=False)
    again = ResultStore(tmp_path / "committed").load()
    pd.testing.assert_frame_equal(again[committed.columns], committed)
    assert (committed["feasible"] == (committed["c2_feasible"] & committed["other_constraints_met"])).all()
    pd.testing.assert_frame_equal(aggregate(as_old), aggregate(committed))


def test_an_append_replaces_a_job_record_and_keeps_the_previous_table(tmp_path) -> None:
    store = ResultStore(tmp_path)
    store.append([record("tour", 0), record("tour", 1, epb=3e-5)])
    first = pd.read_parquet(store.parquet)
    store.append([record("tour", 0, epb=9e-5)])                                        # replaces one
    df = store.load()
    assert list(df["instance"]) == [0, 1] and list(df["energy_per_bit_j"]) == [9e-5, 3e-5]
    pd.testing.assert_frame_equal(pd.read_parquet(store.previous), first)
    assert not list(store.pending.iterdir())


def test_compact_rewrites_a_snappy_table_as_zstd_with_equal_values(tmp_path) -> None:
    import pyarrow.parquet as pq

    from sagin_bench.results import main as results_main
    rows = [record(f"s{i % 3}", instance=i, epb=1e-5 * (1 + i / 7), bits_per_gt=json.dumps([i / 3.0] * 40))
            for i in range(200)]
    frame(rows).to_parquet(tmp_path / "records.parquet", index=False, compression="snappy")
    before = ResultStore(tmp_path).load()
    assert results_main(["compact", str(tmp_path)]) == 0
    pd.testing.assert_frame_equal(ResultStore(tmp_path).load(), before)
    meta = pq.ParquetFile(tmp_path / "records.parquet").metadata.row_group(0)
    assert meta.column(0).compression == "ZSTD"
    epb = next(meta.column(i) for i in range(meta.num_columns) if meta.column(i).path_in_schema == "energy_per_bit_j")
    assert "BYTE_STREAM_SPLIT" in epb.encodings                          # the float columns grouped by byte
    ResultStore(tmp_path).append([record("new", instance=999)])          # appends keep the compression
    assert pq.ParquetFile(tmp_path / "records.parquet").metadata.row_group(0).column(0).compression == "ZSTD"


def test_traces_are_written_as_xz_and_older_gzip_ones_still_read(tmp_path) -> None:
    import gzip

    from sagin_bench.results import Job, ResultStore

    store = ResultStore(tmp_path)
    new, old = Job("f", 0, "a", 0, "quick"), Job("f", 1, "a", 0, "quick")
    assert store.write_trace(new, {"x": [1.5, 2]}).name == f"{new.label}.json.xz"
    (store.traces / f"{old.label}.json.gz").write_bytes(gzip.compress(json.dumps({"y": 3}).encode(), mtime=0))
    assert store.read_trace(new.label) == {"x": [1.5, 2]} and store.read_trace(old.label) == {"y": 3}
    assert store.has_trace(new) and store.has_trace(old) and store.read_trace("f__i2__a__s0") is None
