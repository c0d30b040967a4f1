"""The model-based family: SCA bounds against the exact relaxation, monotone SCA, rounding, IPOPT agreement."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import scipy.sparse as sps
import torch

from sagin_bench.evaluate import evaluate
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.physics.scheduling import scheduled_gt
from sagin_bench.solver import WORK_DIR_ENV, load_solver
from sagin_bench.system import SystemModel
from solvers import schedule
from solvers.heuristics import HoverSolver, PatrolSolver
from solvers.nlp import solve_nlp
from solvers.oracle import ORACLE_BUDGETS, nlp_hessian, nlp_iteration_cap, sca_stage_cache
from solvers.relaxation import continuous_from_plan, link_state, relaxed_score, strongest_pairs
from solvers.sca import RateTangent, ScaOptions, ScaRun, induced_slack, solve_sca, surrogate_induced_slack
from solvers.schedule import ScheduleOptions, _highs, play, raise_worst_share, schedule_milp
from solvers.starts import split_among_uavs, visiting_order

from .conftest import tiny_scenario

HEURISTICS = ("random", "hover", "nearest_gt", "tour", "patrol")
AGREEMENT = 0.10
"""SCA and IPOPT are local methods on a nonconvex problem; their relaxed energies per bit agree within 10 %."""


@pytest.fixture(autouse=True)
def _fresh_sca_stage_cache():
    """Every test solves its own SCA stage: a stage kept in memory by another test (one with a failing solver
    monkeypatched in, say) is not reused."""
    sca_stage_cache.cache_clear()
    yield
    sca_stage_cache.cache_clear()


def oracle_scenario():
    """2 UAVs, 2 GTs, 10 slots; demands that take several slots (so scheduling and flight matter) but that
    the heuristics can meet."""
    return tiny_scenario(slots=10, gts={"positions_m": [[20.0, 10.0], [60.0, 70.0]], "demand_bits": [1.2e8, 1.0e8]})


def hovering_with_demands(demands_of):
    """``oracle_scenario`` with the demands ``demands_of(rates [N, K] bit/s, t_max s)`` gives from the rates of a
    hovering fleet, its model, and the hovering plan played on it (the schedule step's greedy input)."""
    sc = oracle_scenario()
    model = SystemModel.build(sc)
    hover = play(sc, HoverSolver(), "hover")
    rates = link_state(model, continuous_from_plan(model, hover.plan).positions_m[1:]).rates_bps
    demands = demands_of(rates, sc.uavs.slot_max_s)
    sc = sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": demands})})
    return sc, model, play(sc, HoverSolver(), "hover")


@pytest.fixture(scope="module")
def tiny():
    sc = oracle_scenario()
    model = SystemModel.build(sc)
    return sc, model, continuous_from_plan(model, PatrolSolver().solve(sc, 0, "quick").plan)


@pytest.fixture(scope="module")
def sca_run(tiny):
    sc, model, start = tiny
    return solve_sca(model, start, ScaOptions(max_iterations=60))


def test_induced_slack_is_m6s_induced_term() -> None:
    sc = oracle_scenario()
    rotor = SystemModel.build(sc).rotor
    speeds = np.linspace(0.0, 10.0, 41)
    t = 2.0
    power = propulsion_power_w(torch.as_tensor(speeds), torch.zeros(41, dtype=torch.float64), rotor).numpy()
    profile = rotor.P0_w * (1 + 3 * speeds**2 / rotor.U_tip_mps**2)
    parasite = 0.5 * rotor.d0 * rotor.rho_kg_m3 * rotor.s * rotor.G_m2 * speeds**3
    z = induced_slack(speeds * t, np.full(41, t), rotor.v0_mps)
    np.testing.assert_allclose(rotor.P1_w * z / t, power - profile - parasite, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(t**4 / z**2, z**2 + (speeds * t) ** 2 / rotor.v0_mps**2, rtol=1e-10)


def test_surrogate_energy_is_above_the_true_energy_and_tight_at_the_expansion_point() -> None:
    rng = np.random.default_rng(0)
    v0 = 4.3
    move_l = rng.uniform(-10, 10, (500, 2))
    t_l = rng.uniform(1, 3, 500)
    z_l = induced_slack(np.linalg.norm(move_l, axis=-1), t_l, v0)
    move = rng.uniform(-10, 10, (500, 2))
    t = rng.uniform(1, 3, 500)
    surrogate = surrogate_induced_slack(move, t, move_l, z_l, v0)
    assert np.all(surrogate >= induced_slack(np.linalg.norm(move, axis=-1), t, v0) * (1 - 1e-9))
    np.testing.assert_allclose(surrogate_induced_slack(move_l, t_l, move_l, z_l, v0), z_l, rtol=1e-6)


def test_surrogate_rate_is_below_the_rate_everywhere_and_equal_at_the_expansion_point(tiny) -> None:
    sc, model, start = tiny
    centres = start.positions_m[1:]
    links = link_state(model, centres)
    tangent = RateTangent.at(model, centres, links)
    np.testing.assert_allclose(tangent.lower_bound_bps(centres), links.rates_bps, rtol=1e-10)
    np.testing.assert_allclose(tangent.frozen_rate_bps(centres), links.rates_bps, rtol=1e-10)
    rng = np.random.default_rng(1)
    for _ in range(20):
        other = centres + rng.normal(0.0, 30.0, centres.shape)
        assert np.all(tangent.lower_bound_bps(other) <= tangent.frozen_rate_bps(other) * (1 + 1e-12))


def test_sca_converges_monotonically_and_meets_the_demands(tiny, sca_run) -> None:
    sc, model, start = tiny
    assert sca_run.status == "converged", sca_run.status
    accepted = [it for it in sca_run.log if it.accepted]
    assert len(accepted) >= 3
    efficiency = [it.energy_per_bit_j for it in sca_run.log if it.phase == "efficiency"]
    assert all(b <= a for a, b in zip(efficiency, efficiency[1:], strict=False))
    assert sca_run.score.energy_per_bit_j < relaxed_score(model, start).energy_per_bit_j
    assert sca_run.score.shortfall_bits.sum() == 0
    # the iterate obeys the relaxation's constraints
    plan, g, u = sca_run.plan, sc.grid, sc.uavs
    move = np.diff(plan.positions_m, axis=0)
    assert np.all(np.abs(move[..., 0]) + np.abs(move[..., 1]) <= g.cell_m * (1 + 1e-5))
    assert np.all(np.linalg.norm(move[..., :2], axis=-1) <= u.vmax_h_mps * plan.slot_s[:, None] * (1 + 1e-5) + 1e-6)
    assert np.all(plan.shares_s.sum(axis=0) <= plan.slot_s * (1 + 1e-9))


def test_relaxed_score_of_a_discrete_plan_is_the_evaluators(tiny) -> None:
    sc, model, _ = tiny
    plan = PatrolSolver().solve(sc, 0, "quick").plan
    score = relaxed_score(model, continuous_from_plan(model, plan))
    ev = evaluate(sc, plan)
    assert score.energy_j == pytest.approx(ev.energy_j, rel=1e-12)
    np.testing.assert_allclose(score.bits, ev.bits_per_gt, rtol=1e-9)


@pytest.fixture(scope="module")
def scored(tiny):
    sc = tiny[0]
    return {name: evaluate(sc, load_solver(name).solve(sc, 0, "quick").plan)
            for name in (*HEURISTICS, "sca_oracle", "nlp_oracle")}


def test_oracles_round_to_feasible_plans_that_beat_every_c2_feasible_heuristic(scored) -> None:
    meeting = {n: ev.energy_per_bit_j for n, ev in scored.items() if n in HEURISTICS and ev.c2_satisfied_fraction == 1}
    assert meeting, "the test family must let some heuristic meet every demand"
    for oracle in ("sca_oracle", "nlp_oracle"):
        ev = scored[oracle]
        assert ev.feasible and not ev.violations
        assert ev.c2_satisfied_fraction == 1
        assert ev.energy_per_bit_j < min(meeting.values()), (oracle, ev.energy_per_bit_j, meeting)
    # the NLP polishes the SCA's best answer and keeps the better plan
    assert scored["nlp_oracle"].energy_per_bit_j <= scored["sca_oracle"].energy_per_bit_j


def test_ipopt_and_sca_agree(tiny) -> None:
    sc = tiny[0]
    relaxed = {n: load_solver(n).solve(sc, 0, "quick").info.extra["relaxed_energy_per_bit_j"]
               for n in ("sca_oracle", "nlp_oracle")}
    assert relaxed["nlp_oracle"] == pytest.approx(relaxed["sca_oracle"], rel=AGREEMENT)


def test_ipopt_hands_on_the_link_state_its_score_was_computed_with(tiny, sca_run) -> None:
    sc, model, _ = tiny
    result = solve_nlp(model, sca_run.plan, np.asarray(sc.gts.demand_bits, dtype=np.float64) * 1.03, 5)
    fresh = link_state(model, result.plan.positions_m[1:])
    for field in dataclasses.fields(fresh):
        np.testing.assert_array_equal(getattr(result.links, field.name), getattr(fresh, field.name))
    np.testing.assert_array_equal(result.score.bits, relaxed_score(model, result.plan).bits)


def test_a_failing_subproblem_is_a_status_not_a_crash(tiny, monkeypatch) -> None:
    import cvxpy as cp

    def fail(*args, **kwargs):
        raise cp.SolverError("clarabel exploded")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    sc, model, start = tiny
    result = solve_sca(model, start, ScaOptions(max_iterations=50))
    assert result.status == "trust_region"
    assert all(it.status.startswith("solver_error: clarabel exploded") for it in result.log)
    np.testing.assert_array_equal(result.plan.positions_m, start.positions_m)
    solved = load_solver("sca_oracle").solve(sc, 0, "smoke")
    assert evaluate(sc, solved.plan).other_constraints_met and "patrol/sca: max_iterations" in solved.info.notes


def test_the_same_budget_gives_the_same_plan_whatever_the_clock(monkeypatch) -> None:
    """Budgets are counts: a clock that jumps 20 s at every reading (a loaded machine) changes nothing (the
    time-capped budgets before stopped the SCA at once here)."""
    sc = oracle_scenario()
    calm = load_solver("sca_oracle").solve(sc, 0, "smoke")
    ticks = iter(range(10**9))
    real = time.perf_counter
    monkeypatch.setattr(time, "perf_counter", lambda: real() + 20.0 * next(ticks))
    sca_stage_cache.cache_clear()                      # solve again, not from the SCA stage kept in memory
    loaded = load_solver("sca_oracle").solve(sc, 0, "smoke")
    for name in ("cells", "levels", "slot_s", "votes", "ma", "phases"):
        np.testing.assert_array_equal(getattr(loaded.plan, name), getattr(calm.plan, name))
    assert loaded.info.status == calm.info.status and loaded.info.iterations == calm.info.iterations
    assert loaded.info.extra["stopped_by_time"] == 0


def test_the_schedule_milp_meets_demands_that_round_robin_misses() -> None:
    """Hover in place with round-robin votes gives each GT half the slots; demands that need 7 of the 10 slots
    for GT 0 and 2 for GT 1 are missed by it and met by the MILP on the same trajectory."""
    sc = oracle_scenario()
    model = SystemModel.build(sc)
    hover = play(sc, HoverSolver(), "hover")
    rates = link_state(model, continuous_from_plan(model, hover.plan).positions_m[1:]).rates_bps      # [N, K]
    t = sc.uavs.slot_max_s
    demands = [7 * t * float(rates[:, 0].min()), 2 * t * float(rates[:, 1].min())]
    sc = sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": demands})})
    greedy = play(sc, HoverSolver(), "hover")
    assert not greedy.c2_met, "round robin must miss a demand here"
    done = schedule_milp(sc, model, greedy, ScheduleOptions(), "hover")
    ev = evaluate(sc, done.played.plan)
    assert done.status.split()[0] in ("milp", "lp-completed", "share") and ev.feasible and ev.c2_satisfied_fraction == 1
    np.testing.assert_array_equal(done.played.plan.cells, greedy.plan.cells)        # the trajectory is kept
    np.testing.assert_allclose(ev.bits_per_gt, done.played.bits_per_gt, rtol=1e-9)


def test_the_feasibility_first_schedule_meets_demands_the_restricted_milp_cannot() -> None:
    """Hovering, GT 1's rate is below GT 0's in every slot, so a schedule restricted to each slot's best GT and
    each GT's best slot (plus round robin's pairs) can give GT 1 at most 6 of the 10 slots; its demand takes 6.5.
    Stage 1 over every pair reaches it (worst share >= 1), and stage 2 keeps every demand met."""
    sc = oracle_scenario()
    model = SystemModel.build(sc)
    hover = play(sc, HoverSolver(), "hover")
    rates = link_state(model, continuous_from_plan(model, hover.plan).positions_m[1:]).rates_bps      # [N, K]
    assert (rates[:, 1] < rates[:, 0]).all()
    t = sc.uavs.slot_max_s
    demands = [2 * t * float(rates[:, 0].min()), 6.5 * t * float(rates[:, 1].min())]
    sc = sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": demands})})
    greedy = play(sc, HoverSolver(), "hover")
    restricted = ScheduleOptions(gts_per_slot=1, slots_per_gt=1)
    done = schedule_milp(sc, model, greedy, restricted, "hover")
    ev = evaluate(sc, done.played.plan)
    assert ev.feasible and ev.c2_satisfied_fraction == 1, done.status
    assert done.worst_share >= 1.0
    assert (scheduled_gt(torch.as_tensor(done.played.plan.votes), 2).numpy() == 1).sum() >= 7


def test_stage_one_proves_a_trajectory_cannot_meet_the_demands_and_the_shortfall_is_ranked() -> None:
    """Demands of 6 and 6 slots in 10: no schedule meets both (worst share < 1), and the plan kept is the one of
    least mean relative shortfall that the ranking's key prefers, never worse than round robin."""
    sc, model, greedy = hovering_with_demands(lambda rates, t: [6 * t * float(rates[:, 0].max()),
                                                                6 * t * float(rates[:, 1].max())])
    demands = sc.gts.demand_bits
    done = schedule_milp(sc, model, greedy, ScheduleOptions(), "hover")
    assert done.worst_share < 1.0 and not done.played.c2_met
    assert done.played.rank() <= greedy.rank()
    shortfall = np.maximum(np.asarray(demands) - done.played.bits_per_gt, 0) / np.asarray(demands)
    assert shortfall.mean() == pytest.approx(1 - 10 / 12, rel=2e-2)     # 10 slots of the 12 wanted, all at t_max


def test_visiting_order_is_the_shortest_path_on_a_line_and_runs_go_to_the_nearest_uav() -> None:
    points = np.array([[0.0, 0.0], [50.0, 0.0], [10.0, 0.0], [40.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    order = visiting_order(points)
    assert order in ([0, 2, 4, 5, 3, 1], [1, 3, 5, 4, 2, 0])
    tours = split_among_uavs(order, points, np.array([[60.0, 0.0], [-5.0, 0.0]]))
    assert tours == [[1, 3, 5], [0, 2, 4]]


def test_strongest_pairs_keeps_each_slots_best_gts_and_each_gts_best_slots() -> None:
    rates = np.array([[5.0, 1.0, 0.0, 2.0],
                      [4.0, 3.0, 1.0, 0.0],
                      [0.0, 2.0, 6.0, 1.0]])                          # [K=3, N=4]
    keep = strongest_pairs(rates, gts_per_slot=1, slots_per_gt=1)
    expected = np.array([[1, 0, 0, 1],                                  # slot bests: GT 0, 1, 2, 0
                         [1, 1, 0, 0],                                  # GT bests: slot 0, 0, 2
                         [0, 0, 1, 0]], dtype=bool)
    np.testing.assert_array_equal(keep, expected)
    assert strongest_pairs(rates, None, None).all()


def test_the_sca_resumed_in_pieces_is_the_sca_run_at_once(tiny) -> None:
    sc, model, start = tiny
    whole = ScaRun(model, start, ScaOptions(max_iterations=6)).advance(6).result()
    pieces = ScaRun(model, start, ScaOptions(max_iterations=6)).advance(2).advance(1).advance(10).result()
    np.testing.assert_array_equal(pieces.plan.positions_m, whole.plan.positions_m)
    np.testing.assert_array_equal(pieces.plan.shares_s, whole.plan.shares_s)
    assert pieces.status == whole.status and len(pieces.log) == len(whole.log) <= 6


def test_restricted_pairs_leave_the_other_shares_at_zero_and_all_pairs_change_nothing(tiny) -> None:
    sc, model, start = tiny
    few = ScaRun(model, start, ScaOptions(max_iterations=1, gts_per_slot=1, slots_per_gt=1))
    assert len(few.sub.pair_gt) == sc.num_gts * sc.slots, "K = 2 < 3 x 1: no restriction"
    three = tiny_scenario(slots=10, gts={"positions_m": [[20.0, 10.0], [60.0, 70.0], [75.0, 20.0]],
                                         "demand_bits": [4e7, 4e7, 4e7]})
    model3 = SystemModel.build(three)
    patrol = continuous_from_plan(model3, PatrolSolver().solve(three, 0, "quick").plan)
    full = ScaRun(model3, patrol, ScaOptions(max_iterations=3)).advance(3).result()
    every = ScaRun(model3, patrol, ScaOptions(max_iterations=3, gts_per_slot=1, slots_per_gt=three.slots))
    assert len(every.sub.pair_gt) == three.num_gts * three.slots, "each GT's N best slots: every pair, restricted path"
    every = every.advance(3).result()
    np.testing.assert_allclose(every.plan.shares_s, full.plan.shares_s, rtol=1e-6, atol=1e-9)
    hover = continuous_from_plan(model3, HoverSolver().solve(three, 0, "quick").plan)   # round robin shares
    run = ScaRun(model3, hover, ScaOptions(max_iterations=3, gts_per_slot=1, slots_per_gt=1))
    allowed = np.zeros_like(hover.shares_s, dtype=bool)
    allowed[run.sub.pair_gt, run.sub.pair_slot] = True
    assert not allowed.all() and (allowed >= (hover.shares_s > 0)).all()
    assert (run.advance(3).result().plan.shares_s[~allowed] == 0).all()


def test_ipopt_gets_fewer_iterations_on_larger_instances() -> None:
    quick = ORACLE_BUDGETS["quick"]
    paper = oracle_scenario().model_copy(update={"slots": 60})       # N J K = 60 * 2 * 2 = 240
    assert nlp_iteration_cap(paper, quick) == quick.nlp_iterations
    sizes = {"slots": 100, "uavs": paper.uavs.model_copy(update={"count": 10})}
    big = paper.model_copy(update=sizes)                                 # N J K = 100 * 10 * 2 = 2000
    assert big.slots * big.num_uavs * big.num_gts == 2000
    assert nlp_iteration_cap(big, dataclasses.replace(quick, nlp_work=2000 * 42.0)) == 42


def test_ipopt_uses_the_exact_hessian_only_where_its_iterations_are_not_capped() -> None:
    quick = ORACLE_BUDGETS["quick"]
    small = oracle_scenario().model_copy(update={"slots": 60})
    assert nlp_hessian(small, quick) == "exact"
    assert nlp_hessian(small, dataclasses.replace(quick, nlp_work=240 * 42.0)) == "limited-memory"
    assert nlp_hessian(small, dataclasses.replace(quick, nlp_hessian="limited-memory")) == "limited-memory"


def test_nlp_oracle_reuses_the_sca_stage_of_sca_oracle_in_memory_and_on_disk(tmp_path, monkeypatch) -> None:
    """nlp_oracle after sca_oracle on the same instance and budget does not solve the SCA stage again (in this
    process, or from the cache folder in a fresh process), and returns the plan it returns without the cache."""
    sc = oracle_scenario()
    sca_stage_cache.cache_clear()
    fresh = load_solver("nlp_oracle").solve(sc, 0, "smoke")
    assert fresh.info.extra["sca_stage_cached"] == 0
    monkeypatch.setenv(WORK_DIR_ENV, str(tmp_path))
    sca_stage_cache.cache_clear()
    sca = load_solver("sca_oracle").solve(sc, 0, "smoke")
    assert sca.info.extra["sca_stage_cached"] == 0 and len(list(tmp_path.glob("sca_stage/sca_stage_*.npz"))) == 1
    sca_stage_cache.cache_clear()                      # a fresh process: only the folder is left
    reused = load_solver("nlp_oracle").solve(sc, 0, "smoke")
    assert reused.info.extra["sca_stage_cached"] == 1
    for name in ("cells", "levels", "slot_s", "votes", "ma", "phases"):
        np.testing.assert_array_equal(getattr(reused.plan, name), getattr(fresh.plan, name))
    assert not list(tmp_path.glob("sca_stage/*.tmp"))
    sca_stage_cache.cache_clear()


def test_a_job_needing_a_stage_another_job_is_computing_waits_for_it(tmp_path, monkeypatch) -> None:
    """The claim on a stage's key is exclusive across open files (as across worker processes): a second claimant
    blocks until the first releases it, and then finds the stored stage instead of solving it again."""
    import threading

    monkeypatch.setenv(WORK_DIR_ENV, str(tmp_path))
    sc, cache = oracle_scenario(), sca_stage_cache()
    order: list[str] = []
    with cache.claim(sc, "smoke"):
        second = threading.Thread(target=lambda: (cache.claim(sc, "smoke").__enter__(), order.append("second")))
        second.start()
        second.join(timeout=0.5)
        assert second.is_alive() and order == []                 # blocked while the first holds the key
        order.append("first")
    second.join(timeout=5)
    assert order == ["first", "second"]
    sca_stage_cache.cache_clear()


def test_the_worst_share_search_swaps_where_no_single_move_helps_and_never_lowers_it() -> None:
    """Two GTs each on the other's good slot: moving either slot empties a GT, the swap triples both shares."""
    gts, worst = raise_worst_share(np.array([[3.0, 1.0], [1.0, 3.0]]), np.array([1, 0]))
    assert gts.tolist() == [0, 1] and worst == 3.0
    rng = np.random.default_rng(0)
    for _ in range(20):
        gain = rng.uniform(0.0, 1.0, (4, 15))
        start = rng.integers(0, 4, 15)
        before = np.bincount(start, gain[start, np.arange(15)], minlength=4).min()
        gts, worst = raise_worst_share(gain, start)
        assert worst >= before
        assert worst == pytest.approx(np.bincount(gts, gain[gts, np.arange(15)], minlength=4).min(), rel=1e-12)
    _, capped = raise_worst_share(np.array([[3.0, 1.0], [1.0, 3.0]]), np.array([1, 0]), target=1.0)
    assert capped == 1.0                                 # already at the target: nothing changes


def test_the_lp_completed_schedule_matches_the_exact_milp_within_its_gap() -> None:
    """Stage 2's fast path (branching only in the slots the LP leaves fractional, certified against the LP's bound)
    plays within the MIP gap of the exact MILP over every pair (no restriction, no fixing, gap 0): the speed-up
    costs no more than the gap HiGHS is asked to close."""
    sc, model, greedy = hovering_with_demands(lambda rates, t: [4 * t * float(rates[:, 0].min()),
                                                                3.5 * t * float(rates[:, 1].min())])
    fast = schedule_milp(sc, model, greedy, ScheduleOptions(), "hover")
    exact = schedule_milp(sc, model, greedy, ScheduleOptions(fix_integral_lp=False, gts_per_slot=None,
                                                              slots_per_gt=None, mip_rel_gap=0.0, node_limit=10**6),
                          "hover")
    assert fast.played.c2_met and exact.played.c2_met
    assert fast.played.energy_per_bit_j <= exact.played.energy_per_bit_j * (1 + ScheduleOptions().mip_rel_gap)


def test_highs_gives_up_only_once_its_bound_is_above_the_cutoff() -> None:
    """``_highs``'s give-up (the certified completion's): a cutoff above the MILP's optimum changes nothing; one
    below it leaves no solution at or below the cutoff (max 5 x0 + 4 x1 + 3 x2, 2 x0 + 3 x1 + x2 <= 4, binary:
    optimum -8 at (1, 0, 1), LP bound -26/3)."""
    cost = np.array([-5.0, -4.0, -3.0])
    matrix = sps.csr_matrix(np.array([[2.0, 3.0, 1.0]]))
    args = (cost, matrix, np.array([-np.inf]), np.array([4.0]), np.zeros(3), np.ones(3), np.ones(3),
            ScheduleOptions(mip_rel_gap=0.0), 60.0, None)
    exact, _ = _highs(*args)
    np.testing.assert_allclose(exact, [1.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_array_equal(_highs(*args, give_up_above=-7.5)[0], exact)
    below, _ = _highs(*args, give_up_above=-8.2)
    assert below is None or float(cost @ below) > -8.2


def test_the_give_up_never_changes_the_schedule(monkeypatch) -> None:
    """The schedule step with the certified completion's give-up is the one without it (the give-up stops only a
    MILP whose every answer would fail the certificate): at the default gap (certificate passes) and at gap 0
    (it fails, so the warm MILP decides)."""
    sc, model, greedy = hovering_with_demands(lambda rates, t: [3 * t * float(rates[:, 0].min()),
                                                                3 * t * float(rates[:, 1].min())])
    plain = schedule._highs

    def never_give_up(*args, give_up_above: float = np.inf):
        return plain(*args)

    for options, status in ((ScheduleOptions(), "lp-completed"), (ScheduleOptions(mip_rel_gap=0.0), "milp")):
        fast = schedule_milp(sc, model, greedy, options, "hover")
        with monkeypatch.context() as patch:
            patch.setattr(schedule, "_highs", never_give_up)
            slow = schedule_milp(sc, model, greedy, options, "hover")
        assert fast.status == slow.status == status and fast.milps == slow.milps
        np.testing.assert_array_equal(fast.played.plan.votes, slow.played.plan.votes)
        np.testing.assert_array_equal(fast.played.plan.slot_s, slow.played.plan.slot_s)
        assert fast.played.energy_j == slow.played.energy_j
