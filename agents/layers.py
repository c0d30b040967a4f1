"""Per-UAV layers with their weights stacked along a leading UAV axis and applied in one batched product.

Every UAV j has its own weights, held as ``[J, in, out]`` tensors, or (``shared``) all UAVs use one set, held as
``[1, in, out]`` and expanded over the UAV axis (parameter sharing: every UAV's experience trains the same
weights, J times the samples per weight; each UAV still acts on its own observation and messages). Activations are
laid out UAV-major, ``[J, B, features]``, so a layer is one ``baddbmm`` over all UAVs and copies at once: there is
no Python loop over UAV modules (a loop of nn.Modules was 2 to 18x slower).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _orthogonal_stack(num_uavs: int, fan_in: int, fan_out: int, gain: float) -> torch.Tensor:
    """``[J, in, out]`` weights, each UAV's slice orthogonally initialised (at construction only)."""
    weight = torch.empty(num_uavs, fan_in, fan_out)
    for slice_ in weight:
        nn.init.orthogonal_(slice_, gain=gain)
    return weight


class StackedLinear(nn.Module):
    """y_j = x_j W_j + b_j for every UAV j at once.

    Args:
        num_uavs: J.
        fan_in: input features.
        fan_out: output features.
        gain: orthogonal-initialisation gain (sqrt(2) before a ReLU, small for output heads).
        shared: one set of weights for every UAV.
    """

    def __init__(self, num_uavs: int, fan_in: int, fan_out: int, gain: float = math.sqrt(2.0),
                 shared: bool = False) -> None:
        super().__init__()
        copies = 1 if shared else num_uavs
        self.weight = nn.Parameter(_orthogonal_stack(copies, fan_in, fan_out, gain))
        self.bias = nn.Parameter(torch.zeros(copies, 1, fan_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[J, B, in]`` -> ``[J, B, out]``."""
        return _stacked_affine(self.bias, x, self.weight)


def _stacked_affine(bias: torch.Tensor, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``bias + x @ weight`` per UAV, ``x [J, B, in]``; shared ``[1, ...]`` weights are expanded over the J UAVs."""
    j = x.shape[0]
    return torch.baddbmm(bias.expand(j, -1, -1), x, weight.expand(j, -1, -1))


class StackedLSTMCell(nn.Module):
    """One LSTM cell per UAV (the belief extractor g_nu of the paper), all UAVs in one product.

    Gates i, f, g, o = [x, h] W_j + b_j; c' = sigma(f) c + sigma(i) tanh(g); h' = sigma(o) tanh(c').
    The forget-gate bias starts at 1.

    Args:
        num_uavs: J.
        input_size: features of the belief input x.
        hidden_size: H, the belief width.
        shared: one set of weights for every UAV.
    """

    def __init__(self, num_uavs: int, input_size: int, hidden_size: int, shared: bool = False) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        copies = 1 if shared else num_uavs
        self.weight = nn.Parameter(_orthogonal_stack(copies, input_size + hidden_size, 4 * hidden_size, 1.0))
        bias = torch.zeros(copies, 1, 4 * hidden_size)
        bias[..., hidden_size:2 * hidden_size] = 1.0
        self.bias = nn.Parameter(bias)

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [J, B, in]``, ``h, c [J, B, H]`` -> new ``(h, c)``, each ``[J, B, H]``."""
        gates = _stacked_affine(self.bias, torch.cat((x, h), dim=-1), self.weight)
        i, f, g, o = gates.chunk(4, dim=-1)
        c_new = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c_new), c_new


def neighbour_mean(adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Mean of the neighbours' vectors (M21 adjacency), zeros for a UAV without neighbours.

    A fixed-slot concatenation cannot hold a neighbour set that changes every slot; the mean is a
    concatenation whose neighbour slots share one encoder weight, scaled by 1 / |N_j|.

    Args:
        adj: ``[B, J, J]`` boolean, adj[b, j, i] True when i is j's neighbour.
        x: ``[J, B, F]`` one vector per UAV (what each sends).

    Returns:
        ``[J, B, F]`` mean over i in N_j of x_i.
    """
    weights = adj.to(x.dtype)
    weights = weights / weights.sum(dim=-1, keepdim=True).clamp_min(1.0)
    return torch.bmm(weights, x.transpose(0, 1)).transpose(0, 1)


class SetStateEncoder(nn.Module):
    """The size-free state encoder: ``n`` token observations (``agents.tokens``) -> ``[J, B, out]``.

    Each of the ``n`` parts (the own observation, and with neighbours their mean) is encoded alike: the local
    entries by one linear layer, every GT token by one network shared over the GTs, pooled by mean and max over
    the K tokens (permutation-invariant, any K); the n parts' codes are concatenated and mapped to ``out``. All
    weights are shared by the UAVs (any J).

    Args:
        parts: n, observations concatenated along the last axis.
        local_dim: LOCAL_OBS, the local entries of each part.
        token_dim: features per GT token.
        width: E, the code width of the local entries and of each token.
        out: output features.
    """

    def __init__(self, parts: int, local_dim: int, token_dim: int, width: int, out: int) -> None:
        super().__init__()
        self.parts, self.local_dim, self.token_dim, self.width = parts, local_dim, token_dim, width
        self.local = StackedLinear(1, local_dim, width, shared=True)
        self.token = StackedLinear(1, token_dim, width, shared=True)
        self.out = StackedLinear(1, 3 * width * parts, out, shared=True)

    def _part(self, x: torch.Tensor) -> torch.Tensor:
        """``[J, B, LOCAL + K T]`` -> ``[J, B, 3E]``: local code, mean and max of the token codes."""
        j, b, d = x.shape
        k = (d - self.local_dim) // self.token_dim
        local = torch.relu(self.local(x[..., :self.local_dim]))
        tokens = x[..., self.local_dim:].reshape(j, b * k, self.token_dim)
        code = torch.relu(self.token(tokens)).view(j, b, k, self.width)
        if k == 0:
            return torch.cat((local, local.new_zeros(j, b, 2 * self.width)), dim=-1)
        return torch.cat((local, code.mean(dim=2), code.amax(dim=2)), dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [J, B, n D]`` (n parts of D entries) -> ``[J, B, out]``."""
        return self.out(torch.cat([self._part(p) for p in x.chunk(self.parts, dim=-1)], dim=-1))
