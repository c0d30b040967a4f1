"""The six MARL methods: shapes, neighbour masks, Proposition 2 timing, gradient flow, consensus, stacked layers."""

from __future__ import annotations

import math

import pytest
import scipy.stats
import torch

from agents.a2c import consensus_weights
from agents.heads import SIGMA_INIT, ActionSpace, PolicyHeads, SampledAction
from agents.layers import StackedLinear, StackedLSTMCell, neighbour_mean
from agents.methods import METHODS, Carry, ConseNet, Method

SPACE = ActionSpace(num_ma=4, num_gts=3, phase_dim=2, slot_min_s=1.0, slot_max_s=3.0)
J, B, D = 4, 3, 5
FIRST_INFLUENCE = {"neurcomm": -1, "commnet": -1, "dial": -1, "fprint": 0, "ia2c": None, "consenet": None}
"""Slot offset, after tau + d_ji, at which UAV i's state at tau first changes UAV j's belief (None: never)."""


def build(name: str, dtype: torch.dtype = torch.float64) -> Method:
    torch.manual_seed(0)
    return METHODS[name](J, D, SPACE, hidden=8).to(dtype)


def chain(batch: int = B) -> torch.Tensor:
    """``[B, J, J]`` the path 0 - 1 - 2 - 3 (d_30 = 3)."""
    adj = torch.zeros(J, J, dtype=torch.bool)
    for i in range(J - 1):
        adj[i, i + 1] = adj[i + 1, i] = True
    return adj.expand(batch, J, J)


def play(policy: Method, obs: torch.Tensor, adj: torch.Tensor) -> list[torch.Tensor]:
    """Beliefs h[n] ``[J, B, H]`` of a greedy play of ``obs [T, B, J, D]`` on a fixed graph."""
    carry, beliefs = policy.initial_carry(obs.shape[1]), []
    for o in obs:
        out, h, c = policy.step(o, adj, carry)
        action = policy.actor.sample(out, greedy=True)
        carry = Carry(h, c, out.fingerprint(), action.onehot(SPACE))
        beliefs.append(h)
    return beliefs


def test_methods_are_the_paper_six() -> None:
    assert set(METHODS) == {"neurcomm", "ia2c", "consenet", "fprint", "dial", "commnet"}


@pytest.mark.parametrize("name", sorted(METHODS))
def test_shapes_ranges_and_an_isolated_uav(name: str) -> None:
    policy = build(name, torch.float32)
    obs = torch.rand(B, J, D)
    adj = chain().clone()
    adj[:, 3, :] = adj[:, :, 3] = False                           # UAV 3 has no neighbours
    carry = policy.initial_carry(B)
    out, h, c = policy.step(obs, adj, carry)
    assert h.shape == c.shape == (J, B, 8)
    assert [lg.shape for lg in out.logits] == [(J, B, n) for n in SPACE.categories]
    assert out.concentration1.shape == (J, B, SPACE.phase_dim) and bool((out.concentration1 >= 1).all())
    action = policy.actor.sample(out)
    log_prob, entropy = policy.actor.log_prob_and_entropy(out, action)
    value = policy.value(h, adj, action.onehot(SPACE), obs)
    assert log_prob.shape == value.shape == (J, B) and entropy.shape == (len(SPACE.head_names), J, B)
    assert bool(torch.isfinite(log_prob).all() & torch.isfinite(value).all())
    env_action = action.to_env(SPACE)
    assert env_action.hor.shape == (B, J) and env_action.phase.shape == (B, J, 2)
    assert bool(torch.isclose(env_action.slot.unsqueeze(-1), SPACE.slot_durations_s().float()).any(-1).all())
    assert bool((env_action.phase.abs() <= math.pi).all())
    # the isolated UAV's belief ignores everyone else's state; no UAV at all with neighbours also works
    other = obs.clone()
    other[:, :3] += 1.0
    _, h_other, _ = policy.step(other, adj, carry)
    assert torch.equal(h_other[3], h[3])
    _, h_alone, _ = policy.step(obs, torch.zeros_like(adj), carry)
    assert bool(torch.isfinite(h_alone).all())


def test_commnet_belief_input_is_the_reference_form_with_an_unsquashed_state_term() -> None:
    """x = relu(W S_V) + W' mean_N h[n-1] (the reference implementation's CommNet). The paper's tanh(W S_V) capped
    the state term at 1 while the linear belief term grew about 4 x larger, so every LSTM unit saturated and the
    critic's explained variance stayed 0.00 on every family (docs/marl.md)."""
    policy = build("commnet")
    obs, adj = 3.0 * torch.rand(J, B, D, dtype=torch.float64), chain()    # [J, B, D]: belief_input's layout
    carry = policy.initial_carry(B)
    carry = Carry(torch.randn_like(carry.h), carry.c, carry.fingerprint, carry.last_action)
    state = policy.enc_state(policy._with_neighbours(obs, adj))
    expected = torch.relu(state) + policy.enc_belief(neighbour_mean(adj, carry.h))
    assert torch.allclose(policy.belief_input(obs, adj, carry), expected)
    assert float(torch.relu(state).max()) > 1.0            # the state term is not capped at 1, as tanh capped it


@pytest.mark.parametrize("name", sorted(METHODS))
def test_proposition_2_first_influence_of_a_state_on_a_belief(name: str) -> None:
    """Perturb UAV 0's state at slot tau; UAV j (d_j0 = j hops on the path) first changes at tau + d - 1
    (state, belief messages: neurcomm, commnet, dial), tau + d (fingerprints only: fprint), or never."""
    policy, tau, steps = build(name), 1, 7
    obs = torch.rand(steps, B, J, D, dtype=torch.float64)
    base = play(policy, obs, chain())
    obs[tau, :, 0] += 1.0
    moved = play(policy, obs, chain())
    for j in range(1, J):
        changed = [n for n in range(steps) if not torch.equal(base[n][j], moved[n][j])]
        offset = FIRST_INFLUENCE[name]
        if offset is None:
            assert changed == [], (j, changed)
        else:
            assert changed and changed[0] == tau + j + offset, (j, changed)
    assert not torch.equal(base[tau][0], moved[tau][0])               # the own belief reacts at once


@pytest.mark.parametrize("name", ["neurcomm", "commnet", "dial"])
def test_beliefs_carry_gradient_to_the_neighbours_weights(name: str) -> None:
    """Proposition 3: UAV 0's weights make h_0[0], which UAV 2 (d = 2) receives through UAV 1: its belief h_2[n]
    depends on them first at n = 2 (a loss on h_2 reaches UAV 0's encoder from then on)."""
    policy = build(name)
    obs = torch.rand(3, B, J, D, dtype=torch.float64)
    beliefs = play(policy, obs, chain())
    weight = policy.enc_state.weight
    for n, reaches in ((0, False), (1, False), (2, True)):
        grad = torch.autograd.grad(beliefs[n][2].sum(), weight, retain_graph=True)[0]
        assert (float(grad[0].abs().sum()) > 0.0) == reaches, n


def test_fingerprints_carry_no_gradient() -> None:
    policy = build("fprint")
    obs = torch.rand(3, B, J, D, dtype=torch.float64)
    beliefs = play(policy, obs, chain())
    grads = torch.autograd.grad(beliefs[2][1].sum(), policy.enc_state.weight)[0]
    assert float(grads[1].abs().sum()) > 0.0                          # its own weights learn
    assert float(grads[0].abs().sum() + grads[2].abs().sum()) == 0.0  # the fingerprints' senders do not


def test_consensus_averages_every_uav_at_once() -> None:
    adj = chain(2).unsqueeze(0)                                        # [T=1, B=2, J, J]
    weights = consensus_weights(adj)
    third, half = 1 / 3, 1 / 2
    want = torch.tensor([[half, half, 0, 0], [third, third, third, 0], [0, third, third, third], [0, 0, half, half]])
    torch.testing.assert_close(weights, want)
    policy = build("consenet")
    assert isinstance(policy, ConseNet)
    before = policy.lstm.weight.detach().clone()
    encoder = policy.enc_state.weight.detach().clone()
    policy.after_update(weights)
    torch.testing.assert_close(policy.lstm.weight.detach(), torch.einsum("ji,iab->jab", want.double(), before))
    assert torch.equal(policy.enc_state.weight.detach(), encoder)     # only the LSTM and the critic are averaged


def test_stacked_layers_equal_per_uav_torch_modules() -> None:
    torch.manual_seed(1)
    x, h, c = torch.rand(J, B, 6), torch.rand(J, B, 5), torch.rand(J, B, 5)
    linear, cell = StackedLinear(J, 6, 5), StackedLSTMCell(J, 6, 5)
    y = linear(x)
    h_new, c_new = cell(x, h, c)
    for j in range(J):
        ref = torch.nn.Linear(6, 5)
        ref.weight.data, ref.bias.data = linear.weight[j].T.detach(), linear.bias[j, 0].detach()
        torch.testing.assert_close(y[j], ref(x[j]))
        lstm = torch.nn.LSTMCell(6, 5)
        lstm.weight_ih.data, lstm.weight_hh.data = cell.weight[j, :6].T.detach(), cell.weight[j, 6:].T.detach()
        lstm.bias_ih.data, lstm.bias_hh.data = cell.bias[j, 0].detach(), torch.zeros(20)
        want_h, want_c = lstm(x[j], (h[j], c[j]))
        torch.testing.assert_close(h_new[j], want_h)
        torch.testing.assert_close(c_new[j], want_c)


def test_neighbour_mean_by_hand() -> None:
    x = torch.arange(J, dtype=torch.float32).view(J, 1, 1).expand(J, B, 1)
    mean = neighbour_mean(chain(), x)[:, 0, 0]
    torch.testing.assert_close(mean, torch.tensor([1.0, 1.0, 2.0, 2.0]))
    assert float(neighbour_mean(torch.zeros(B, J, J, dtype=torch.bool), x).abs().sum()) == 0.0


def test_log_prob_of_the_greedy_action_is_finite_at_the_bounds() -> None:
    policy = build("ia2c", torch.float32)
    out, _, _ = policy.step(torch.rand(B, J, D), chain(), policy.initial_carry(B))
    edge = SampledAction(torch.zeros(5, J, B, dtype=torch.int64), torch.full((J, B, 2), 1e-6), torch.zeros(J, B, 0))
    log_prob, _ = policy.actor.log_prob_and_entropy(out, edge)
    assert bool(torch.isfinite(log_prob).all())


def test_full_mode_phase_head_is_a_wrapped_gaussian() -> None:
    """The M-phase head's log-density and entropy are a Normal's (scipy), its phases wrapped into [-pi, pi)."""
    space = ActionSpace(num_ma=4, num_gts=3, phase_dim=6, slot_min_s=1.0, slot_max_s=3.0, periodic_phases=True)
    torch.manual_seed(0)
    heads = PolicyHeads(J, 8, space).double()
    assert space.beta_dim == 0 and space.angle_dim == 6
    out = heads(torch.randn(J, B, 8, dtype=torch.float64))
    assert out.concentration1.shape == (J, B, 0) and out.angle_mean.shape == (J, B, 6)
    torch.testing.assert_close(out.angle_log_std.exp(), torch.full((J, 1, 6), SIGMA_INIT, dtype=torch.float64))
    action = heads.sample(out)
    action.angle[0, 0, 0] = 7.0                                  # a latent beyond pi wraps to 7 - 2 pi
    phase = action.to_env(space).phase
    assert phase.shape == (B, J, 6) and bool(((phase >= -math.pi) & (phase < math.pi)).all())
    assert float(phase[0, 0, 0]) == pytest.approx(7.0 - 2.0 * math.pi)
    log_prob, entropy = heads.log_prob_and_entropy(out, action)
    mean, std = out.angle_mean.detach().numpy(), out.angle_log_std.exp().detach().numpy()
    gauss = scipy.stats.norm.logpdf(action.angle.numpy(), mean, std).sum(-1)
    gauss_entropy = scipy.stats.norm.entropy(scale=std).sum(-1)
    heads.space = ActionSpace(num_ma=4, num_gts=3, phase_dim=0, slot_min_s=1.0, slot_max_s=3.0)
    others, others_entropy = heads.log_prob_and_entropy(out, action)       # the categorical terms
    torch.testing.assert_close(log_prob - others, torch.from_numpy(gauss))
    torch.testing.assert_close(entropy[-1], torch.from_numpy(gauss_entropy).expand(J, B))
    torch.testing.assert_close(entropy[:-1], others_entropy)


def test_the_slot_head_reaches_t_min_and_so_the_kinematic_least_duration() -> None:
    """A categorical over evenly spaced durations with both ends: t_min is a choice (M4 then gives the moves' least
    duration), t_max too; the fingerprint holds the five heads' probabilities."""
    heads = PolicyHeads(J, 8, SPACE)
    out = heads(torch.randn(J, B, 8))
    out.logits[4] = torch.tensor([50.0, 0.0, 0.0, 0.0]).expand(J, B, 4)
    slot = heads.sample(out).to_env(SPACE).slot
    assert bool((slot == SPACE.slot_min_s).all())
    torch.testing.assert_close(SPACE.slot_durations_s()[[0, -1]], torch.tensor([1.0, 3.0], dtype=torch.float64))
    assert out.fingerprint().shape == (J, B, SPACE.onehot_dim)


def test_votes_for_met_gts_are_masked_unless_every_gt_is_met() -> None:
    """The extended observation's last K entries are the remaining-demand fractions (the env's own); a GT with 0
    left gets probability 0 and is never drawn, and where all are met nothing is masked."""
    from sagin_bench.env import BatchedEnv, EnvOptions
    from tests.conftest import tiny_scenario

    sc = tiny_scenario()
    env = BatchedEnv(sc, 2, EnvOptions(observation="extended", ris_mode="aligned", record=False))
    env.bits_per_gt[0] = torch.tensor([2e6, 0.0], dtype=torch.float64)   # copy 0: GT 0 met
    env.bits_per_gt[1] = torch.tensor([2e6, 3e6], dtype=torch.float64)   # copy 1: both met
    obs = env.observe()
    space = ActionSpace(num_ma=1, num_gts=2, phase_dim=0, slot_min_s=1.0, slot_max_s=3.0, mask_votes=True)
    torch.manual_seed(0)
    policy = METHODS["ia2c"](2, env.obs_dim, space, hidden=8)
    out, _, _ = policy.step(obs, torch.zeros(2, 2, 2, dtype=torch.bool), policy.initial_carry(2))
    probs = torch.softmax(out.logits[3], dim=-1)                          # [J, B, K]
    assert bool((probs[:, 0, 0] == 0).all()) and bool((probs[:, 1] > 0).all())
    votes = torch.stack([policy.actor.sample(out).indices[3] for _ in range(200)])
    assert bool((votes[:, :, 0] == 1).all())
    _, entropy = policy.actor.log_prob_and_entropy(out, policy.actor.sample(out))
    assert bool(torch.isfinite(entropy).all())


def _extended_obs(k: int, generator: torch.Generator) -> torch.Tensor:
    """``[B, J, 4 + 3K]`` an extended observation: local part, GT offsets in [-1, 1], remaining fractions (one 0)."""
    local = torch.rand(B, J, 4, generator=generator, dtype=torch.float64)
    offsets = 2.0 * torch.rand(B, J, 2 * k, generator=generator, dtype=torch.float64) - 1.0
    remaining = torch.rand(B, 1, k, generator=generator, dtype=torch.float64).expand(B, J, k).clone()
    remaining[..., 0] = 0.0
    return torch.cat((local, offsets, remaining), dim=-1)


def test_gt_scored_votes_follow_the_gts_when_their_order_is_permuted() -> None:
    """The GT-scored vote uses the same weights for every GT: permuting the GTs' entries of the observation
    permutes the vote logits the same way and leaves the move logits (toward the vote's mean offset) unchanged;
    the met GT (remaining 0) is masked wherever it goes."""
    k = 3
    space = ActionSpace(num_ma=4, num_gts=k, phase_dim=0, slot_min_s=1.0, slot_max_s=3.0, mask_votes=True,
                        gt_heads=True, grid_span=(9, 9))
    torch.manual_seed(0)
    heads = PolicyHeads(J, 8, space).double()
    for p in heads.parameters():            # move the heads off their near-uniform start so the test can fail
        p.data.normal_(0.0, 0.5)
    obs = _extended_obs(k, torch.Generator().manual_seed(1)).transpose(0, 1)       # [J, B, D]
    perm = torch.tensor([2, 0, 1])
    offsets = obs[..., 4:4 + 2 * k].unflatten(-1, (k, 2))[..., perm, :].flatten(-2)
    permuted = torch.cat((obs[..., :4], offsets, obs[..., 4 + 2 * k:][..., perm]), dim=-1)
    h = torch.randn(J, B, 8, dtype=torch.float64)
    out, out_p = heads(h, obs), heads(h, permuted)
    torch.testing.assert_close(out_p.logits[3], out.logits[3][..., perm])
    torch.testing.assert_close(out_p.logits[0], out.logits[0])
    torch.testing.assert_close(out_p.logits[1], out.logits[1])
    assert bool((torch.softmax(out.logits[3], -1)[..., 0] == 0).all())
    assert float(out.logits[3][..., 1:].detach().std()) > 0.1          # the logits depend on the GTs' entries


def test_shared_weights_give_every_uav_the_same_policy_of_its_own_inputs() -> None:
    """Parameter sharing: as many encoder, LSTM and actor weights for J = 4 UAVs as for one; two UAVs with the same
    observation and carry get the same policy, different observations different ones; the critic heads stay per
    UAV (PopArt rescales each); one UAV's loss trains the shared weights; the policy file round-trips."""
    from agents.checkpoint import policy_from_record, policy_record

    torch.manual_seed(0)
    shared = METHODS["neurcomm"](J, D, SPACE, hidden=8, shared=True).double()
    single = METHODS["neurcomm"](1, D, SPACE, hidden=8).double()
    count = lambda m: sum(p.numel() for n, p in m.named_parameters() if not n.startswith("critic"))  # noqa: E731
    assert count(shared) == count(single)
    assert shared.critic.weight.shape[0] == J
    obs = torch.rand(B, J, D, dtype=torch.float64)
    obs[:, 1] = obs[:, 0]
    adj = torch.zeros(B, J, J, dtype=torch.bool)                    # no neighbours: the inputs are the UAV's own
    out, h, _ = shared.step(obs, adj, shared.initial_carry(B))
    torch.testing.assert_close(out.logits[0][0], out.logits[0][1])
    assert not torch.allclose(out.logits[0][0], out.logits[0][2])
    out.logits[0][3].sum().backward()
    assert float(shared.lstm.weight.grad.abs().sum()) > 0
    again = policy_from_record(policy_record(shared, {}, half=False), "p.pt").double()
    assert again.shared
    torch.testing.assert_close(again.step(obs, adj, again.initial_carry(B))[0].logits[0], out.logits[0].detach())


def test_consensus_with_shared_weights_averages_only_the_critic_heads() -> None:
    """With shared weights the LSTM is one set already; ConseNet's consensus then averages the per-UAV critics."""
    torch.manual_seed(0)
    policy = ConseNet(J, D, SPACE, hidden=8, shared=True).double()
    lstm_before = policy.lstm.weight.detach().clone()
    critic_before = policy.critic.weight.detach().clone()
    weights = torch.full((J, J), 1.0 / J, dtype=torch.float64)
    policy.after_update(weights)
    torch.testing.assert_close(policy.lstm.weight.detach(), lstm_before)
    torch.testing.assert_close(policy.critic.weight.detach(), critic_before.mean(0, keepdim=True).expand(J, -1, -1))


def test_a_time_reading_critic_reads_the_slot_entry_alone_and_round_trips() -> None:
    """``critic_time``: V changes with the observation's slot entry n / N and with no other entry (h, the neighbours'
    actions and the slot entry are its inputs); the paper's critic ignores the slot entry given h; the policy file
    keeps the option, and a file without the key (every older one) loads the paper's critic."""
    from agents.checkpoint import policy_from_record, policy_record
    from agents.methods import SLOT_ENTRY

    torch.manual_seed(0)
    timed, plain = (METHODS["fprint"](J, D, SPACE, hidden=8, critic_time=t).double() for t in (True, False))
    h, onehot = torch.randn(J, B, 8, dtype=torch.float64), torch.zeros(J, B, SPACE.onehot_dim, dtype=torch.float64)
    adj, obs = chain(), torch.rand(B, J, D, dtype=torch.float64)
    later, other = obs.clone(), obs.clone()
    later[..., SLOT_ENTRY] += 0.5
    other[..., 0] += 0.5                                                 # a non-slot entry
    with torch.no_grad():
        timed.critic.weight[:, -2:] = 1.0                                 # the time features' weights
        assert not torch.allclose(timed.value(h, adj, onehot, later), timed.value(h, adj, onehot, obs))
        torch.testing.assert_close(timed.value(h, adj, onehot, other), timed.value(h, adj, onehot, obs))
        torch.testing.assert_close(plain.value(h, adj, onehot, later), plain.value(h, adj, onehot, obs))
    record = policy_record(timed, {}, half=False)
    assert record["critic_time"] is True
    again = policy_from_record(record, "p.pt").double()
    torch.testing.assert_close(again.value(h, adj, onehot, later), timed.value(h, adj, onehot, later).detach())
    older = policy_record(plain, {}, half=False)
    del older["critic_time"]
    assert not policy_from_record(older, "p.pt").critic_time
