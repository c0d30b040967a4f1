"""TDMA scheduling: M16 plurality vote, M26 the same vote per cell, M17 bits delivered per GT."""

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


def cell_schedule(votes: torch.Tensor, gt_cells: torch.Tensor, num_cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """M26: each cell's scheduled GT, the most voted among the UAVs voting in the cell (ties to the lowest GT index).

    UAV j's vote names GT k and so cell c(k) (M25); it transmits in that cell only. With one cell this is M16.

    Args:
        votes: ``[..., J]`` integer GT index voted by each UAV, in 0..K-1.
        gt_cells: ``[K]`` integer cell c(k) of each GT, in 0..C-1.
        num_cells: C.

    Returns:
        ``[..., C]`` scheduled GT of each cell (for a cell without voters, its lowest GT, which gets no rate:
        M27 sums over no UAV), and ``[..., C, J]`` the member mask, True where UAV j votes in cell c (S_c[n]).
    """
    counts = F.one_hot(votes, gt_cells.shape[0]).sum(dim=-2)                                # [..., K]
    cell_ids = torch.arange(num_cells, device=votes.device)
    in_cell = gt_cells == cell_ids.unsqueeze(-1)                                              # [C, K]
    served = torch.where(in_cell, counts.unsqueeze(-2), -1).argmax(dim=-1)                    # first max: lowest GT
    members = gt_cells[votes].unsqueeze(-2) == cell_ids.unsqueeze(-1)                         # [..., C, J]
    return served, members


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
