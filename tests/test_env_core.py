"""The batched core: plan replay equals the environment's totals, M3/M4 repairs, rewards, graph, bad actions."""

import math

import numpy as np
import pytest
import torch

from sagin_bench.env import ActionError, Actions, BatchedEnv, EnvOptions, EpisodeOverError, adjacency, parallel_env
from sagin_bench.evaluate import evaluate
from sagin_bench.physics.ris import Reflection, cascaded_amplitude, ris_link
from sagin_bench.scenario import family_names, load_scenario
from tests.conftest import tiny_scenario


def random_actions(env: BatchedEnv, gen: torch.Generator, slot_low: float | None = None) -> Actions:
    """Uniformly random valid actions for every copy and UAV."""
    sc, (b, j) = env.scenario, (env.num_envs, env.num_uavs)
    u = sc.uavs
    low = u.slot_min_s if slot_low is None else slot_low
    return Actions(
        hor=torch.randint(0, 5, (b, j), generator=gen), ver=torch.randint(0, 3, (b, j), generator=gen),
        ma=torch.randint(0, sc.num_ma_positions, (b, j), generator=gen),
        vote=torch.randint(0, sc.num_gts, (b, j), generator=gen),
        slot=low + (u.slot_max_s - low) * torch.rand(b, j, generator=gen, dtype=env.dtype),
        phase=(2 * torch.rand(b, j, env.phase_dim, generator=gen, dtype=env.dtype) - 1) * math.pi,
    )


def run_episode(env: BatchedEnv, seed: int = 0) -> list:
    gen = torch.Generator().manual_seed(seed)
    env.reset()
    results = []
    while not env.done:
        results.append(env.step(random_actions(env, gen)))
    return results


@pytest.mark.parametrize("family", family_names())
@pytest.mark.parametrize("mode", ["full", "gradient", "aligned"])
def test_replayed_plan_equals_environment_totals(family: str, mode: str) -> None:
    env = BatchedEnv(load_scenario(family, 0), num_envs=2, options=EnvOptions(ris_mode=mode), dtype=torch.float64)
    run_episode(env)
    for copy in range(2):
        ev = evaluate(env.scenario, env.recorded_plan(copy))
        assert ev.other_constraints_met, ev.violations[:3]
        assert ev.energy_j == pytest.approx(float(env.energy_per_uav_j[copy].sum()), rel=1e-9)
        np.testing.assert_allclose(ev.energy_per_uav_j, env.energy_per_uav_j[copy].numpy(), rtol=1e-9)
        np.testing.assert_allclose(ev.bits_per_gt, env.bits_per_gt[copy].numpy(), rtol=1e-9, atol=1e-6)


def test_slot_duration_follows_m4() -> None:
    sc = tiny_scenario(uavs={"vmax_h_mps": 5.0})       # a one-cell move needs 2 s
    env = BatchedEnv(sc, 1, dtype=torch.float64)
    a = Actions(hor=torch.tensor([[2, 4]]), ver=torch.tensor([[2, 2]]), ma=torch.zeros(1, 2, dtype=torch.long),
                vote=torch.zeros(1, 2, dtype=torch.long), slot=torch.tensor([[1.0, 1.4]], dtype=torch.float64),
                phase=torch.zeros(1, 2, 4, dtype=torch.float64))
    env.step(a)                       # UAV 0 moves east: mean 1.2 s is raised to 10 m / 5 m/s = 2 s
    hover = Actions(**{**a.__dict__, "hor": torch.tensor([[4, 4]])})
    env.step(hover)                   # nobody moves: the mean of the proposals, 1.2 s
    assert env.recorded_plan().slot_s.tolist() == pytest.approx([2.0, 1.2])


def test_moves_off_the_grid_or_level_range_become_hover() -> None:
    sc = tiny_scenario(grid={"level_min": 50, "level_max": 50})
    env = BatchedEnv(sc, 1, dtype=torch.float64)
    a = Actions(hor=torch.tensor([[1, 0]]), ver=torch.tensor([[0, 1]]), ma=torch.zeros(1, 2, dtype=torch.long),
                vote=torch.zeros(1, 2, dtype=torch.long), slot=torch.full((1, 2), 2.0, dtype=torch.float64),
                phase=torch.zeros(1, 2, 4, dtype=torch.float64))
    env.step(a)                       # UAV 0 at (0, 0) goes south: off the grid; both try to change level
    assert env.cells[0].tolist() == [[0, 0], [5, 6]]
    assert env.levels[0].tolist() == [50, 50]


def test_reward_is_m22_and_demand_aware_counts_only_unmet_bits() -> None:
    sc = tiny_scenario(gts={"positions_m": [[0.0, 0.0], [50.0, 50.0]], "demand_bits": [1.0e7, 1.0e12]})
    paper = BatchedEnv(sc, 1, dtype=torch.float64)
    aware = BatchedEnv(sc, 1, EnvOptions(reward="demand_aware"), dtype=torch.float64)
    a = random_actions(paper, torch.Generator().manual_seed(1))
    a = Actions(**{**a.__dict__, "vote": torch.zeros(1, 2, dtype=torch.long)})
    r_paper, r_aware = paper.step(a), aware.step(a)
    expected = r_paper.bits[0] / r_paper.energy_j[0] * 1e-6                  # Mbit per joule
    torch.testing.assert_close(r_paper.reward[0], expected)
    assert float(r_paper.bits[0]) > 1e7                                       # the slot delivers more than D_0
    torch.testing.assert_close(r_aware.reward[0], 1e7 / r_aware.energy_j[0] * 1e-6)
    r_again = aware.step(Actions(**{**a.__dict__}))                           # GT 0 is satisfied now
    assert torch.all(r_again.reward == 0)


def test_aligned_mode_cophases_each_uav_toward_its_vote() -> None:
    sc = load_scenario("deep_urban", 0)
    env = BatchedEnv(sc, 1, EnvOptions(ris_mode="aligned"), dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    a = random_actions(env, gen)
    a = Actions(**{**a.__dict__, "vote": torch.full((1, sc.num_uavs), 3)})
    env.step(a)
    plan = env.recorded_plan()
    model = env.model
    pos = model.positions_m(torch.from_numpy(plan.cells[1]), torch.from_numpy(plan.levels[1]))
    antenna = pos[..., :2] + model.ma_offsets_m[torch.from_numpy(plan.ma[0])]
    antenna = torch.cat([antenna, pos[..., 2:]], dim=-1)
    # each UAV alone, with its recorded phases, reaches the closed-form co-phased power
    for j in range(sc.num_uavs):
        g_ur = ris_link(antenna[j:j + 1], model.ris, sc.radio.wavelength_m, sc.radio.xi)
        g_rg = model.g_rg.select(torch.tensor(3))
        h = cascaded_amplitude(g_rg, Reflection.from_phases(torch.from_numpy(plan.phases[0, j:j + 1])), g_ur, 1.0)
        best = sc.num_ris_elements * float(g_ur.scale[0] * g_rg.scale)   # M sqrt(xi)/d_ur sqrt(xi)/d_rg
        assert float(h.abs()[0]) == pytest.approx(best, rel=1e-9)


def test_aligned_beats_random_phases_through_the_ris() -> None:
    sc = load_scenario("deep_urban", 0)
    totals = {}
    for mode in ("full", "aligned"):
        env = BatchedEnv(sc, 4, EnvOptions(ris_mode=mode), dtype=torch.float64)
        gen = torch.Generator().manual_seed(3)
        while not env.done:       # the fleet agrees on the GT, so aligned mode co-phases every UAV toward it
            a = random_actions(env, gen)
            env.step(Actions(**{**a.__dict__, "vote": torch.zeros_like(a.vote)}))
        totals[mode] = float(env.bits_per_gt.sum())
    assert totals["aligned"] > 1.2 * totals["full"]


def test_graph_hops_on_a_chain_and_a_disconnected_uav() -> None:
    cells = [[0, 0], [5, 0], [9, 0], [0, 9]]          # 50 m, 40 m apart, the last far away
    sc = tiny_scenario(comm_radius_m=55.0, uavs={"count": 4, "start_cells": cells, "start_levels": [50] * 4})
    env = BatchedEnv(sc, 2)
    adj, hops = env.graph()
    assert adj[0].tolist() == [[False, True, False, False], [True, False, True, False],
                               [False, True, False, False], [False, False, False, False]]
    inf = math.inf
    assert hops[1].tolist() == [[0, 1, 2, inf], [1, 0, 1, inf], [2, 1, 0, inf], [inf, inf, inf, 0]]


@pytest.mark.parametrize(("key", "value", "message"), [
    ("hor", torch.tensor([[5, 0]]), "uav_0: hor: 5 outside [0, 4] (copy 0)"),
    ("vote", torch.tensor([[0, -1]]), "uav_1: vote: -1 outside"),
    ("ma", torch.tensor([[0.0, 0.0]]), "ma: dtype torch.float32, expected torch.int64"),
    ("vote", torch.tensor([[0, 1]], dtype=torch.int32), "vote: dtype torch.int32, expected torch.int64"),
    ("hor", torch.tensor([[1, 0]], dtype=torch.uint8), "hor: dtype torch.uint8, expected torch.int64"),
    ("slot", torch.tensor([[True, True]]), "slot: dtype torch.bool, expected torch.float32 or torch.float64"),
    ("phase", torch.zeros(1, 2, 4, dtype=torch.complex64), "phase: dtype torch.complex64"),
    ("slot", torch.tensor([[2.0, 3.0]], dtype=torch.float16), "slot: dtype torch.float16"),
    ("slot", torch.tensor([[2.0, torch.nextafter(torch.tensor(3.0), torch.tensor(4.0)).item()]]),
     "uav_1: slot: 3.0000002"),
    ("slot", torch.tensor([[0.5, 2.0]]), "uav_0: slot: 0.5 outside [1, 3]"),
    ("slot", torch.tensor([[2.0, float("nan")]]), "uav_1: slot: nan"),
    ("phase", torch.full((1, 2, 4), 3.2), "uav_0: phase: 3.2"),
    ("phase", torch.zeros(1, 2, 5), "phase: shape (1, 2, 5), expected (1, 2, 4)"),
    ("hor", torch.zeros(2, 2, dtype=torch.long), "hor: shape (2, 2), expected (1, 2)"),
])
def test_bad_actions_are_refused_with_key_and_uav(key, value, message) -> None:
    env = BatchedEnv(tiny_scenario(), 1)
    a = random_actions(env, torch.Generator().manual_seed(0))
    with pytest.raises(ActionError) as err:
        env.step(Actions(**{**a.__dict__, key: value}))
    assert message in str(err.value)
    assert env.slot_index == 0                         # nothing was applied


def test_step_after_the_episode_is_refused() -> None:
    env = BatchedEnv(tiny_scenario(), 1)
    run_episode(env)
    with pytest.raises(EpisodeOverError):
        env.step(random_actions(env, torch.Generator()))
    pz = parallel_env(tiny_scenario())
    pz.reset()
    while pz.agents:
        pz.step({a: pz.action_space(a).sample() for a in pz.agents})
    with pytest.raises(EpisodeOverError):
        pz.step({})


def test_parallel_env_refuses_bad_agent_actions() -> None:
    pz = parallel_env(tiny_scenario(), ris_mode="gradient", action_format="dict")
    pz.reset(seed=0)
    acts = {a: pz.action_space(a).sample() for a in pz.agents}
    for bad, message in ((dict(acts["uav_1"], vote=0.5), "uav_1: vote: must be an integer scalar"),
                         (dict(acts["uav_1"], phase=np.zeros(3)), "uav_1: phase: must be a float array of shape (2,)"),
                         ({k: v for k, v in acts["uav_1"].items() if k != "ma"}, "uav_1: action must be a dict"),
                         (dict(acts["uav_1"], slot=np.array([9.0])), "uav_1: slot[0]: 9.0 outside [1, 3]"),
                         (dict(acts["uav_1"], slot=np.array([3.0 + 1e-7])), "uav_1: slot[0]: 3.0000001"),
                         (dict(acts["uav_1"], hor=np.uint64(2**64 - 1)), "uav_1: hor: 18446744073709551615 outside"),
                         (dict(acts["uav_1"], ma=np.int64(1)), "uav_1: ma: 1 outside [0, 0]")):
        with pytest.raises(ActionError) as err:
            pz.step({**acts, "uav_1": bad})
        assert message in str(err.value)
    with pytest.raises(ActionError, match="missing"):
        pz.step({"uav_0": acts["uav_0"]})


def test_observation_ignores_non_neighbours() -> None:
    """Agent 0's observation is the same whatever a UAV outside its neighbourhood does."""
    cells = [[0, 0], [1, 0], [9, 9]]
    sc = tiny_scenario(comm_radius_m=30.0, uavs={"count": 3, "start_cells": cells, "start_levels": [50] * 3})
    for observation in ("local", "extended"):
        obs0 = None
        for far_move in range(5):
            pz = parallel_env(sc, observation=observation, action_format="dict", dtype="float64")
            _, infos = pz.reset(seed=0)
            # numeric infos: a bool mask and the finite unreachable sentinel J = 3
            assert infos["uav_0"]["neighbours"].tolist() == [False, True, False]
            assert infos["uav_0"]["hop_distances"].tolist() == [0.0, 1.0, 3.0]
            acts = {a: pz.action_space(a).sample() for a in pz.agents}
            acts["uav_2"]["hor"] = np.int64(far_move)
            acts["uav_2"]["vote"] = np.int64(1)   # the far UAV never decides the schedule
            for a in ("uav_0", "uav_1"):
                acts[a]["vote"] = np.int64(0)
            obs, *_ = pz.step(acts)
            # local: everything; extended: all but the GT-broadcast remaining-demand fractions (documented global)
            own = obs["uav_0"] if observation == "local" else obs["uav_0"][:4 + 2 * 2]
            if obs0 is None:
                obs0 = own
            np.testing.assert_array_equal(own, obs0)


def test_extended_observation_content() -> None:
    sc = tiny_scenario()
    env = BatchedEnv(sc, 1, EnvOptions(observation="extended"), dtype=torch.float64)
    obs = env.reset()
    assert obs.shape == (1, 2, 4 + 3 * 2)
    # UAV 1 at cell (5, 5) = (50, 50) m; GT 1 at (50, 50): relative position 0; GT 0 at (0, 0): -50 / 90 m
    np.testing.assert_allclose(obs[0, 1, 4:8].numpy(), [-50 / 90, -50 / 90, 0.0, 0.0])
    np.testing.assert_allclose(obs[0, 1, 8:].numpy(), [1.0, 1.0])
    run_episode(env)
    remaining = env.observe()[0, 0, 8:]
    assert float(remaining.min()) < 1.0 and bool(torch.all((remaining >= 0) & (remaining <= 1)))


def test_float32_default_and_device_spelling() -> None:
    env = BatchedEnv(tiny_scenario(), 3)
    assert env.reset().dtype == torch.float32
    results = run_episode(env)
    assert results[-1].done and results[-1].reward.dtype == torch.float32
    indexed = BatchedEnv(tiny_scenario(), 2, device="cpu:0")        # "cpu:0" and "cpu" are the same device
    run_episode(indexed)
    pz = parallel_env(tiny_scenario(), device="cpu:0")
    pz.reset(seed=0)
    pz.step({a: pz.action_space(a).sample() for a in pz.agents})


def test_float32_slot_at_an_unrepresentable_t_max_stays_inside_c6() -> None:
    """t_max = 2.7 is 2.70000005 in float32; the Box allows it, and the recorded plan must still satisfy C6."""
    sc = tiny_scenario(uavs={"slot_max_s": 2.7})
    pz = parallel_env(sc, action_format="dict")
    pz.reset(seed=0)
    while pz.agents:
        acts = {a: pz.action_space(a).sample() for a in pz.agents}
        for a in acts.values():
            a["slot"] = pz.action_space("uav_0")["slot"].high.copy()        # exactly the Box's bound
            a["hor"] = np.int64(4)
        pz.step(acts)
    ev = evaluate(sc, pz.recorded_plan())
    assert ev.other_constraints_met, ev.violations
    assert max(pz.recorded_plan().slot_s) == 2.7


def test_step_result_pairs_rewards_with_the_graph_of_the_slot_played() -> None:
    """M23 pairs R_i[n] with d_ji[n] of positions q[n-1]; the next slot's graph comes separately."""
    sc = tiny_scenario(comm_radius_m=15.0, uavs={"start_cells": [[0, 0], [1, 0]]})
    env = BatchedEnv(sc, 1, dtype=torch.float64)
    a = random_actions(env, torch.Generator().manual_seed(0))
    a = Actions(**{**a.__dict__, "hor": torch.tensor([[3, 2]]), "ver": torch.full((1, 2), 2)})  # west, east: apart
    result = env.step(a)
    assert result.slot_hops[0].tolist() == [[0.0, 1.0], [1.0, 0.0]]          # neighbours while the slot was played
    assert result.hops[0].tolist() == [[0.0, math.inf], [math.inf, 0.0]]    # 20 m apart afterwards
    assert torch.equal(result.slot_adjacency, adjacency(result.slot_positions_m, 15.0))
