"""M23 and M24 against hand-computed examples, including alpha = 1 and a disconnected UAV."""

import math

import pytest
import torch

from sagin_bench.env import spatial_weights, spatially_discounted_rewards, spatiotemporal_returns

INF = math.inf
# chain 0 - 1 - 2, and UAV 3 alone
HOPS = torch.tensor([[0, 1, 2, INF], [1, 0, 1, INF], [2, 1, 0, INF], [INF, INF, INF, 0]])
R = torch.tensor([1.0, 2.0, 4.0, 8.0])


def test_spatial_discount_by_hand() -> None:
    got = spatially_discounted_rewards(R, HOPS, alpha=0.5)
    # UAV 0: 1 + 0.5 * 2 + 0.25 * 4 = 3; UAV 1: 0.5 + 2 + 2 = 4.5; UAV 2: 0.25 + 1 + 4 = 5.25; UAV 3: 8
    assert got.tolist() == [3.0, 4.5, 5.25, 8.0]


def test_alpha_one_is_the_global_reward_even_when_disconnected() -> None:
    assert spatially_discounted_rewards(R, HOPS, alpha=1.0).tolist() == [15.0] * 4


def test_alpha_zero_is_the_local_reward() -> None:
    assert spatially_discounted_rewards(R, HOPS, alpha=0.0).tolist() == R.tolist()
    assert spatial_weights(HOPS, 0.9)[0, 3] == 0.0


def test_alpha_out_of_range() -> None:
    with pytest.raises(ValueError):
        spatial_weights(HOPS, 1.5)


def test_spatiotemporal_return_by_hand() -> None:
    # two UAVs, always connected (d = 1), T = 3 slots, gamma = 0.5, alpha = 0.5, bootstrap V = (10, 20)
    hops = torch.tensor([[0.0, 1.0], [1.0, 0.0]]).expand(3, 2, 2)
    rewards = torch.tensor([[1.0, 0.0], [0.0, 2.0], [4.0, 4.0]])
    v = torch.tensor([10.0, 20.0])
    got = spatiotemporal_returns(rewards, hops, v, gamma=0.5, alpha=0.5)
    # discounted per slot: UAV 0: 1, 1, 6; UAV 1: 0.5, 2, 6
    # UAV 0: slot 2: 6 + 0.5 * 10 = 11; slot 1: 1 + 5.5 = 6.5; slot 0: 1 + 3.25 = 4.25
    # UAV 1: slot 2: 6 + 10 = 16; slot 1: 2 + 8 = 10; slot 0: 0.5 + 5 = 5.5
    assert got.tolist() == [[4.25, 5.5], [6.5, 10.0], [11.0, 16.0]]


def test_spatiotemporal_return_restarts_at_episode_end() -> None:
    hops = torch.zeros(3, 1, 1)
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    dones = torch.tensor([False, True, False])
    got = spatiotemporal_returns(rewards, hops, torch.tensor([100.0]), gamma=0.9, alpha=0.9, dones=dones)
    # slot 2 starts a new episode: 3 + 0.9 * 100; slot 1 ends one: 2; slot 0: 1 + 0.9 * 2
    assert got[:, 0].tolist() == pytest.approx([2.8, 2.0, 93.0])


def test_batched_shapes() -> None:
    hops = torch.zeros(5, 7, 3, 3)
    out = spatiotemporal_returns(torch.ones(5, 7, 3), hops, torch.zeros(7, 3), gamma=0.99, alpha=0.8)
    assert out.shape == (5, 7, 3)
