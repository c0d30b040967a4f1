"""The action formats: box and multidiscrete decode to the same Actions, plans and errors as the dict format."""

import math

import numpy as np
import pytest
import torch

from sagin_bench.env import ActionError, Actions, BatchedEnv, EnvOptions
from sagin_bench.env.actions import ActionLayout
from sagin_bench.scenario import load_scenario
from tests.conftest import tiny_scenario


def grid_actions(env: BatchedEnv, gen: torch.Generator, bins: int) -> Actions:
    """Random valid actions with continuous entries on the multidiscrete bins' grid (every format holds them)."""
    sc, (b, j) = env.scenario, (env.num_envs, env.num_uavs)
    low, high = (torch.as_tensor(v, dtype=torch.float64) for v in env.action_layout.continuous_bounds())
    t = torch.randint(0, bins, (b, j, 1 + env.phase_dim), generator=gen) / (bins - 1)
    continuous = (low * (1 - t) + high * t).to(env.dtype)
    return Actions(hor=torch.randint(0, 5, (b, j), generator=gen), ver=torch.randint(0, 3, (b, j), generator=gen),
                   ma=torch.randint(0, sc.num_ma_positions, (b, j), generator=gen),
                   vote=torch.randint(0, sc.num_gts, (b, j), generator=gen),
                   slot=continuous[..., 0], phase=continuous[..., 1:])


@pytest.mark.parametrize(("family", "mode"), [("paper", "full"), ("paper", "gradient"), ("paper", "aligned"),
                                            ("fixed_antenna", "aligned")])      # Q = 1: a one-choice entry
def test_every_action_format_round_trips_to_the_same_plan(family: str, mode: str) -> None:
    sc = load_scenario(family, 0)
    envs = {fmt: BatchedEnv(sc, 2, EnvOptions(ris_mode=mode, action_format=fmt, action_bins=5), dtype=torch.float64)
            for fmt in ("dict", "box", "multidiscrete")}
    gen = torch.Generator().manual_seed(0)
    while not envs["dict"].done:
        a = grid_actions(envs["dict"], gen, bins=5)
        envs["dict"].step(a)
        for fmt in ("box", "multidiscrete"):
            flat = envs[fmt].action_layout.encode(a)
            assert flat.shape == (2, sc.num_uavs, 5 + envs[fmt].phase_dim)
            decoded = envs[fmt].action_layout.decode(flat, torch.float64)
            for key, value in a.__dict__.items():
                torch.testing.assert_close(getattr(decoded, key), value, rtol=0, atol=1e-12)
            envs[fmt].step(flat)
    want = envs["dict"].recorded_plan(1)
    for fmt in ("box", "multidiscrete"):
        got = envs[fmt].recorded_plan(1)
        for field in ("cells", "levels", "ma", "votes"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
        np.testing.assert_allclose(got.slot_s, want.slot_s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.phases, want.phases, rtol=0, atol=1e-9)


def test_box_choices_cover_the_unit_interval_evenly() -> None:
    layout = ActionLayout("box", (5, 3, 2, 4), (1.0, 3.0), 2)
    x = torch.tensor([0.0, 0.1999, 0.2, 0.5, 0.9999, 1.0], dtype=torch.float64)
    flat = torch.zeros(1, len(x), layout.width, dtype=torch.float64)
    flat[..., 0] = x
    flat[..., 4] = 2.0
    assert layout.decode(flat).hor[0].tolist() == [0, 0, 1, 2, 4, 4]


@pytest.mark.parametrize(("fmt", "entry", "value", "message"), [
    ("box", 1, 1.5, "uav_1: ver: 1.5 outside [0, 1]"),
    ("box", 4, 0.5, "uav_1: slot: 0.5 outside [1, 3]"),
    ("box", 6, math.nan, "uav_1: phase: nan outside"),
    ("multidiscrete", 3, 2, "uav_1: vote: 2 outside [0, 1]"),
    ("multidiscrete", 5, 9, "uav_1: phase[0]: 9 outside [0, 8]"),
])
def test_flat_actions_out_of_range_are_refused_with_uav_and_entry(fmt, entry, value, message) -> None:
    env = BatchedEnv(tiny_scenario(), 1, EnvOptions(ris_mode="gradient", action_format=fmt))
    flat = env.action_layout.encode(grid_actions(env, torch.Generator().manual_seed(0), bins=9))
    flat[0, 1, entry] = value
    with pytest.raises(ActionError, match=message.replace("[", r"\[").replace("]", r"\]")):
        env.step(flat)
    assert env.slot_index == 0


def test_flat_actions_of_the_wrong_kind_are_refused() -> None:
    env = BatchedEnv(tiny_scenario(), 1, EnvOptions(action_format="multidiscrete"))
    with pytest.raises(ActionError, match="expected torch.int64"):
        env.step(torch.zeros(1, 2, env.action_layout.width))
    with pytest.raises(ActionError, match="expected"):
        env.step(torch.zeros(1, 2, 3, dtype=torch.int64))
    with pytest.raises(ValueError, match="action_format must be one of"):
        EnvOptions(action_format="tuple")  # type: ignore[arg-type]
