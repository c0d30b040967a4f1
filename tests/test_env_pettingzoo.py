"""PettingZoo conformance of sagin_v0 for every family and RIS mode."""

import functools
import warnings

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from sagin_bench.env import parallel_env
from sagin_bench.scenario import family_names

CASES = [(f, m) for f in family_names() for m in ("full", "gradient", "aligned")]
# the only two warnings PettingZoo's checks give: the issue asks for a Dict action space, and a UAV at the
# grid corner on the lowest level at slot 0 (the paper's start) has an all-zero local observation
EXPECTED_WARNINGS = ("Action space for each agent probably should be", "Observation numpy array is all zeros")


def _ignore_expected() -> None:
    warnings.simplefilter("error")
    for text in EXPECTED_WARNINGS:
        warnings.filterwarnings("ignore", message=text)


@pytest.mark.parametrize(("family", "mode"), CASES)
def test_parallel_api(family: str, mode: str) -> None:
    with warnings.catch_warnings():
        _ignore_expected()
        parallel_api_test(parallel_env(family, 0, ris_mode=mode), num_cycles=1000)
        parallel_seed_test(lambda: parallel_env(family, 0, ris_mode=mode), num_cycles=50)
        api_test(parallel_to_aec(parallel_env(family, 0, ris_mode=mode)), num_cycles=50)


def test_extended_observation_and_demand_aware_reward_conform() -> None:
    with warnings.catch_warnings():
        _ignore_expected()
        parallel_api_test(parallel_env("dense_gts", 1, ris_mode="aligned", observation="extended",
                                       reward="demand_aware", dtype="float64"), num_cycles=1000)


def test_global_state_for_centralised_critics() -> None:
    env = parallel_env("dense_gts", 0, observation="extended")
    obs, _ = env.reset(seed=0)
    state = env.state()
    assert env.state_space.contains(state)
    assert np.array_equal(state, np.concatenate([obs[a] for a in env.possible_agents]))


def test_render_mode_and_close() -> None:
    env = parallel_env("paper")
    assert env.render_mode is None and parallel_to_aec(env).render_mode is None
    env.close()


def test_docstring_documents_the_env() -> None:
    doc = parallel_env("paper").__class__.__doc__
    for word in ("Agents", "Actions", "Observations", "Rewards", "Infos", "Options", "Version"):
        assert f"**{word}" in doc


@pytest.mark.parametrize("mode", ["full", "gradient", "aligned"])
@pytest.mark.parametrize("action_format", ["box", "multidiscrete"])
def test_flat_action_formats_conform(action_format: str, mode: str) -> None:
    with warnings.catch_warnings():
        _ignore_expected()
        make = functools.partial(parallel_env, "dense_gts", 0, ris_mode=mode, observation="extended",
                                 action_format=action_format)
        parallel_api_test(make(), num_cycles=200)
        parallel_seed_test(make, num_cycles=20)
        api_test(parallel_to_aec(make()), num_cycles=20)


@pytest.mark.parametrize("family", family_names())
def test_observations_stay_within_finite_bounds(family: str) -> None:
    """Random episodes of the extended observation never leave the declared (finite) bounds."""
    env = parallel_env(family, 0, observation="extended", ris_mode="aligned")
    space = env.observation_space("uav_0")
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    obs, infos = env.reset(seed=0)
    while env.agents:
        assert all(space.contains(o) for o in obs.values())
        assert all(i["neighbours"].shape == (len(env.possible_agents),) and i["neighbours"].dtype == bool
                   and np.isfinite(i["hop_distances"]).all() for i in infos.values())
        obs, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})


def test_aligned_mode_has_no_zero_width_action() -> None:
    for action_format in ("dict", "box", "multidiscrete"):
        space = parallel_env("paper", ris_mode="aligned", action_format=action_format).action_space("uav_0")
        shapes = [s.shape for s in space.spaces.values()] if isinstance(space, gym.spaces.Dict) else [space.shape]
        assert all(0 not in shape for shape in shapes)
