"""TDMA scheduling: M16 plurality vote, M17 bits delivered per GT."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def scheduled_gt(votes: torch.Tensor, num_gts: int) -> torch.Tensor:
    """M16: the GT with the most votes; ties go to the lowest GT index.

    Args:
        votes: ``[..., J]`` integer GT index voted by each UAV, in 0..K-1.
        num_gts: K.

    Returns:
        ``[...]`` integer index of the scheduled GT (c_k = 1 for it, 0 for the others).
    """
    counts = F.one_hot(votes, num_gts).sum(dim=-2)
    return counts.argmax(dim=-1)  # torch.argmax returns the first maximum: lowest index wins ties


def delivered_bits(slot_s: torch.Tensor, served_rate_bps: torch.Tensor, served_gt: torch.Tensor,
                   num_gts: int) -> torch.Tensor:
    """M17: bits delivered to each GT, b_k = sum_n t[n] r_k[n], counted once per GT.

    Args:
        slot_s: ``[..., N]`` slot durations, seconds.
        served_rate_bps: ``[..., N]`` rate of the scheduled GT in each slot, bit/s.
        served_gt: ``[..., N]`` scheduled GT index per slot (M16).
        num_gts: K.

    Returns:
        ``[..., K]`` bits.
    """
    bits = slot_s * served_rate_bps
    out = torch.zeros(*bits.shape[:-1], num_gts, dtype=bits.dtype, device=bits.device)
    return out.scatter_add_(-1, served_gt, bits)
