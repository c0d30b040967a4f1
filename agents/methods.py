"""The six MARL methods: one belief update each, on shared per-UAV LSTM, actor heads and critic.

Timing (the paper's Step 1..3, prior-decision): at the start of slot n every UAV j observes S_j[n] and,
over the slot's M21 graph, receives from each neighbour i the message M_i[n] = S_i[n] + pi_i[n-1] + h_i[n-1]
(its state now, its previous policy fingerprint and its previous belief: one hop per slot). It then updates
its belief h_j[n] = LSTM(h_j[n-1], x_j[n]) with the method's input x_j[n] below, acts from pi_j(. | h_j[n])
and its critic is V_j(h_j[n], a_{N_j}[n]) (the neighbours' discrete actions, one-hot, averaged; with ``critic_time``
also tau[n] = n / N and tau[n]^2, read from the observation: a finite horizon's return depends on the time left,
Pardo et al. 2018, "Time Limits in Reinforcement Learning"). The critic's head predicts the return normalised by
per-UAV running statistics (PopArt, ``a2c.update_value_statistics``): V_j = mu_j + sigma_j * head_j(.).

Belief inputs x_i[n] (the paper's Baselines list; "mean_N" is the mean over the neighbours, zeros when
there are none, ``layers.neighbour_mean``; S_V = (S_i, mean_N S)):

- ``ia2c``:     relu(W S_i)
- ``consenet``: relu(W S_i), and after every update each UAV's LSTM and critic become the mean over
  itself and its neighbours, all UAVs simultaneously
- ``fprint``:   concat(relu(W S_i), relu(W' mean_N pi[n-1]))
- ``commnet``:  relu(W S_V) + W' mean_N h[n-1]  (the reference implementation's form; tanh there saturated the LSTM)
- ``dial``:     relu(W S_V) + relu(W' mean_N h[n-1]) + W'' onehot(A_i[n-1])
- ``neurcomm``: concat(relu(W S_V), relu(W' mean_N pi[n-1]), relu(W'' mean_N h[n-1]))  (the paper's "Ours")

Beliefs received from neighbours keep their gradient (a UAV's loss reaches its neighbours' weights,
Proposition 3); fingerprints are detached copies of last slot's policies.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch
from torch import nn

from sagin_bench.env.core import LOCAL_OBS

from .heads import ActionSpace, HeadOutput, PolicyHeads
from .layers import SetStateEncoder, StackedLinear, StackedLSTMCell, neighbour_mean
from .tokens import TOKEN_FEATURES

SET_WIDTH = 32
"""E, the code width of the size-free state encoder's local entries and GT tokens."""
CRITIC_TIME_FEATURES = 2
"""tau = n / N and tau^2, the critic's time features when ``critic_time``."""
SLOT_ENTRY = LOCAL_OBS - 1
"""Index of the slot index n / N in both observation layouts (the last of the LOCAL_OBS local entries)."""


@dataclass
class Carry:
    """What each UAV keeps from the previous slot (and, in messages, sends): ``[J, B, ...]``."""

    h: torch.Tensor
    """``[J, B, H]`` belief h_j[n-1]."""
    c: torch.Tensor
    """``[J, B, H]`` LSTM cell state."""
    fingerprint: torch.Tensor
    """``[J, B, F]`` policy fingerprint pi_j[n-1] (no gradient)."""
    last_action: torch.Tensor
    """``[J, B, A]`` one-hot discrete action A_j[n-1] (DIAL's input)."""


class Method(nn.Module, ABC):
    """Base of the six methods: per-UAV LSTM belief, actor heads and critic; subclasses define ``belief_input``.

    Args:
        num_uavs: J.
        obs_dim: D, each UAV's observation length.
        space: the action space.
        hidden: H, encoder and LSTM width (64 in the paper's setting).
        shared: one set of encoder, LSTM and actor weights for every UAV (parameter sharing); the critic heads stay
            per UAV, since each is rescaled by its UAV's PopArt statistics.
        dual: the state-augmented multipliers' rule (step, window, init) of ``PacedMultipliers`` the policy was
            trained with and plays with (its observation carries their features), or None.
        critic_time: the critic also reads the slot's time tau = n / N and tau^2 (``CRITIC_TIME_FEATURES``); the
            actor is unchanged.

    A size-free space (``space.size_free``, token observations) makes every weight shared, the critic head and its
    PopArt statistics included: the method then plays any J and K (``num_uavs`` and ``obs_dim`` are only the sizes
    it was built at).
    """

    name = "method"
    belief_input_size_factor = 1
    """The belief input's width in units of H."""

    def __init__(self, num_uavs: int, obs_dim: int, space: ActionSpace, hidden: int = 64, shared: bool = False,
                 dual: tuple[float, int, float] | None = None, critic_time: bool = False) -> None:
        super().__init__()
        self.num_uavs, self.obs_dim, self.space, self.hidden, self.shared = num_uavs, obs_dim, space, hidden, shared
        self.dual, self.critic_time = dual, critic_time
        self.build_encoders()
        self.lstm = StackedLSTMCell(num_uavs, self.belief_input_size_factor * hidden, hidden, shared=shared)
        self.actor = PolicyHeads(num_uavs, hidden, space, shared=shared)
        stats = 1 if space.size_free else num_uavs
        critic_in = hidden + space.onehot_dim + (CRITIC_TIME_FEATURES if critic_time else 0)
        self.critic = StackedLinear(num_uavs, critic_in, 1, gain=1.0, shared=space.size_free)
        self.register_buffer("value_mean", torch.zeros(stats, 1))
        """``[J, 1]`` PopArt mean mu_j of UAV j's return targets (``[1, 1]``, one for all UAVs, when size-free)."""
        self.register_buffer("value_std", torch.ones(stats, 1))
        """``[J, 1]`` PopArt scale sigma_j of UAV j's return targets (``[1, 1]`` when size-free)."""
        self.register_buffer("value_updates", torch.zeros((), dtype=torch.int64))
        """How many rollouts the PopArt statistics have seen."""

    @abstractmethod
    def build_encoders(self) -> None:
        """Create the method's encoders (called before the LSTM is built)."""

    @abstractmethod
    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        """x_j[n] ``[J, B, in]`` from ``obs [J, B, D]`` (S[n]), ``adj [B, J, J]`` (slot n's graph) and the carry."""

    @property
    def layout(self) -> str:
        """The observation layout it reads (``agents.tokens``): ``tokens`` when size-free, else ``vector``."""
        return "tokens" if self.space.size_free else "vector"

    def initial_carry(self, batch: int, device: torch.device | str = "cpu", num_uavs: int | None = None) -> Carry:
        """All-zero carry of ``num_uavs`` UAVs (default: J at construction): the state at an episode's start."""
        j, h, s = num_uavs or self.num_uavs, self.hidden, self.space
        dtype = self.lstm.weight.dtype
        zeros = lambda n: torch.zeros(j, batch, n, dtype=dtype, device=device)  # noqa: E731
        return Carry(zeros(h), zeros(h), zeros(s.fingerprint_dim), zeros(s.onehot_dim))

    def step(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> tuple[HeadOutput, torch.Tensor, torch.Tensor]:
        """One belief update and the policy (Step 3); the one recurrent pass that actor and critic share.

        Args:
            obs: ``[B, J, D]`` observations S[n] (the environment's layout).
            adj: ``[B, J, J]`` boolean M21 graph of slot n.
            carry: the previous slot's carry.

        Returns:
            The policy (votes for met GTs masked when ``space.mask_votes``, GT-scored when ``space.gt_heads``), and
            the new belief and cell state h[n], c[n], each ``[J, B, H]``.
        """
        local = obs.transpose(0, 1)
        x = self.belief_input(local, adj, carry)
        h, c = self.lstm(x, carry.h, carry.c)
        return self.actor(h, local), h, c

    def value(self, h: torch.Tensor, adj: torch.Tensor, action_onehot: torch.Tensor,
              obs: torch.Tensor) -> torch.Tensor:
        """Critic V_j(h_j[n], a_{N_j}[n]) ``[J, B]`` (neighbour one-hot actions averaged over N_j; with
        ``critic_time`` also tau = n / N and tau^2, ``obs [B, J, D]``'s slot entry), in return units:
        mu_j + sigma_j * head_j."""
        parts = [h, neighbour_mean(adj, action_onehot)]
        if self.critic_time:
            tau = obs[..., SLOT_ENTRY].transpose(0, 1).unsqueeze(-1).to(h.dtype)          # [J, B, 1]
            parts += [tau, tau.square()]
        raw = self.critic(torch.cat(parts, dim=-1)).squeeze(-1)
        return self.value_mean + self.value_std * raw

    def after_update(self, consensus: torch.Tensor) -> None:  # noqa: B027 - only ConseNet acts here
        """Hook after each optimiser step; ``consensus [J, J]`` row-stochastic neighbourhood weights."""

    def _linear(self, fan_in: int, fan_out: int, **kwargs: float) -> StackedLinear:
        """An encoder layer, shared by the UAVs when the method is."""
        return StackedLinear(self.num_uavs, fan_in, fan_out, shared=self.shared, **kwargs)

    def _state_encoder(self, with_neighbours: bool) -> nn.Module:
        """``[J, B, n D]`` -> ``[J, B, H]`` (n = 2 with the neighbours' mean): linear, or over GT tokens when
        size-free."""
        parts = 2 if with_neighbours else 1
        if self.space.size_free:
            return SetStateEncoder(parts, LOCAL_OBS, TOKEN_FEATURES, SET_WIDTH, self.hidden)
        return self._linear(parts * self.obs_dim, self.hidden)

    @staticmethod
    def _with_neighbours(obs: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """S_V: ``[J, B, 2D]`` own observation and the neighbours' mean."""
        return torch.cat((obs, neighbour_mean(adj, obs)), dim=-1)


class IA2C(Method):
    """Independent A2C: the belief sees only the UAV's own state."""

    name = "ia2c"

    def build_encoders(self) -> None:
        self.enc_state = self._state_encoder(with_neighbours=False)

    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        return torch.relu(self.enc_state(obs))


class ConseNet(IA2C):
    """IA2C with consensus: after each update every UAV's LSTM and critic are averaged over its neighbourhood.

    All UAVs are averaged at once from the pre-update values (theta_j <- sum_i C[j, i] theta_i), never in
    agent order in place (the reference implementation's defect). With shared weights the LSTM is one already,
    and only the per-UAV critic heads are averaged.
    """

    name = "consenet"

    def after_update(self, consensus: torch.Tensor) -> None:
        if self.space.size_free:        # every weight is shared already
            return
        with torch.no_grad():
            averaged = () if self.shared else tuple(self.lstm.parameters())
            for param in (*averaged, *self.critic.parameters()):
                param.copy_(torch.einsum("ji,i...->j...", consensus.to(param.dtype), param))


class FPrint(Method):
    """Fingerprints: own state and the neighbours' previous policies, encoded separately and concatenated."""

    name = "fprint"
    belief_input_size_factor = 2

    def build_encoders(self) -> None:
        self.enc_state = self._state_encoder(with_neighbours=False)
        self.enc_policy = self._linear(self.space.fingerprint_dim, self.hidden)

    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        return torch.cat((torch.relu(self.enc_state(obs)),
                          torch.relu(self.enc_policy(neighbour_mean(adj, carry.fingerprint)))), dim=-1)


class CommNet(Method):
    """CommNet: ReLU-encoded neighbourhood state plus a linear map of the neighbours' mean belief."""

    name = "commnet"

    def build_encoders(self) -> None:
        self.enc_state = self._state_encoder(with_neighbours=True)
        self.enc_belief = self._linear(self.hidden, self.hidden, gain=1.0)

    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        return (torch.relu(self.enc_state(self._with_neighbours(obs, adj)))
                + self.enc_belief(neighbour_mean(adj, carry.h)))


class DIAL(Method):
    """DIAL: ReLU-encoded neighbourhood state and neighbour beliefs, summed, plus the own previous action."""

    name = "dial"

    def build_encoders(self) -> None:
        self.enc_state = self._state_encoder(with_neighbours=True)
        self.enc_belief = self._linear(self.hidden, self.hidden)
        self.enc_action = self._linear(self.space.onehot_dim, self.hidden, gain=1.0)

    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        return (torch.relu(self.enc_state(self._with_neighbours(obs, adj)))
                + torch.relu(self.enc_belief(neighbour_mean(adj, carry.h)))
                + self.enc_action(carry.last_action))


class NeurComm(Method):
    """NeurComm (the paper's "Ours"): neighbourhood state, neighbour fingerprints and neighbour beliefs,
    each through its own ReLU encoder (e^s, e^p, e^h), concatenated into the LSTM g_nu."""

    name = "neurcomm"
    belief_input_size_factor = 3

    def build_encoders(self) -> None:
        self.enc_state = self._state_encoder(with_neighbours=True)
        self.enc_policy = self._linear(self.space.fingerprint_dim, self.hidden)
        self.enc_belief = self._linear(self.hidden, self.hidden)

    def belief_input(self, obs: torch.Tensor, adj: torch.Tensor, carry: Carry) -> torch.Tensor:
        return torch.cat((torch.relu(self.enc_state(self._with_neighbours(obs, adj))),
                          torch.relu(self.enc_policy(neighbour_mean(adj, carry.fingerprint))),
                          torch.relu(self.enc_belief(neighbour_mean(adj, carry.h)))), dim=-1)


METHODS: dict[str, type[Method]] = {cls.name: cls for cls in (NeurComm, IA2C, ConseNet, FPrint, DIAL, CommNet)}
"""The six methods by name."""
