"""Direct and total link gain and rate: M10 direct gain, M14 gain at a GT, M15 rate."""

from __future__ import annotations

import torch


def direct_gain(p_los: torch.Tensor, distance_m: torch.Tensor, xi: float) -> torch.Tensor:
    """M10: expected power gain of the direct UAV-GT link, (1 - p) xi / d^2 = P_LoS xi / d^2.

    Args:
        p_los: ``[...]`` LoS probability P_LoS = 1 - p (M9).
        distance_m: ``[...]`` antenna-GT distance d, metres.
        xi: channel power gain at 1 m (linear).

    Returns:
        ``[...]`` linear power gain.
    """
    return p_los * xi / (distance_m * distance_m)


def gt_gain(p_los: torch.Tensor, distance_m: torch.Tensor, cascaded: torch.Tensor, xi: float,
            members: torch.Tensor | None = None) -> torch.Tensor:
    """M14: gain at a GT, g = sum_j [ (1 - p_j) xi / d_j^2 + p_j |h_j|^2 ], summed over the UAV axis.

    With cells (M27) the sum runs over the UAVs S_c voting in the GT's cell only (``members``).

    Args:
        p_los: ``[..., J]`` LoS probabilities P_LoS = 1 - p of each UAV's direct link.
        distance_m: ``[..., J]`` antenna-GT distances, metres.
        cascaded: ``[..., J]`` complex cascaded amplitudes h_j (M13).
        xi: channel power gain at 1 m (linear).
        members: ``[..., J]`` bool, True for the UAVs summed; None sums every UAV.

    Returns:
        ``[...]`` linear power gain.
    """
    blocked = 1.0 - p_los
    per_uav = direct_gain(p_los, distance_m, xi) + blocked * cascaded.abs().square()
    if members is not None:
        per_uav = torch.where(members, per_uav, 0.0)
    return per_uav.sum(dim=-1)


def rate_bps(gain: torch.Tensor, tx_power_w: float, bandwidth_hz: float, noise_psd_w_per_hz: float) -> torch.Tensor:
    """M15 (for a scheduled GT, c_k = 1): r = B log2(1 + g P / (B N0)).

    Args:
        gain: ``[...]`` linear power gain g (M14).
        tx_power_w: UAV transmit power P, W.
        bandwidth_hz: bandwidth B, Hz.
        noise_psd_w_per_hz: noise power spectral density N0, W/Hz.

    Returns:
        ``[...]`` rate in bit/s.
    """
    snr = gain * (tx_power_w / (bandwidth_hz * noise_psd_w_per_hz))
    return bandwidth_hz * torch.log2(1.0 + snr)
