"""One scenario instance as tensors, and the model's slot computations composed from the physics (M1..M17).

``SystemModel`` is the single place where the physics functions are chained together; the
evaluator and the environment both call it, so they cannot disagree. Everything is batched over
leading dimensions (slots for the evaluator, environments for the environment).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .physics.antenna import antenna_positions_m
from .physics.blockage import direct_link_geometry
from .physics.energy import RotorParams
from .physics.kinematics import uav_positions_m
from .physics.link import gt_gain, rate_bps
from .physics.ris import ArrayLink, Reflection, RisGeometry, cascaded_amplitude, ris_link
from .scenario import Scenario


@dataclass(frozen=True)
class UavLinks:
    """The fleet's antennas (M8) and their channels to the RIS (M11) in one slot."""

    antenna_m: torch.Tensor
    """``[..., J, 3]`` antenna positions a_j, metres."""
    g_ur: ArrayLink
    """``[..., J]`` UAV-RIS channels."""


@dataclass(frozen=True)
class ServedLink:
    """Each UAV's link to the scheduled GT in one slot (the inputs of M14)."""

    p_los: torch.Tensor
    """``[..., J]`` LoS probability of the direct link (M9)."""
    distance_m: torch.Tensor
    """``[..., J]`` antenna-GT distance, metres."""
    cascaded: torch.Tensor
    """``[..., J]`` complex cascaded amplitude h_j (M13)."""


@dataclass(frozen=True)
class SystemModel:
    """The tensors of one scenario instance on one device and dtype (float64 for scoring)."""

    scenario: Scenario
    dtype: torch.dtype
    device: torch.device
    gt_m: torch.Tensor
    """``[K, 3]`` GT positions (z = 0), metres."""
    ma_offsets_m: torch.Tensor
    """``[Q, 2]`` MA offsets, metres."""
    g_rg: ArrayLink
    """``[K]`` RIS-GT channels (M11), fixed for the instance."""
    ris: RisGeometry
    rotor: RotorParams

    @classmethod
    def build(cls, scenario: Scenario, dtype: torch.dtype = torch.float64,
              device: str | torch.device = "cpu") -> SystemModel:
        """Precompute the instance's fixed tensors."""
        device = torch.device(device)
        gts = torch.tensor(scenario.gts.positions_m, dtype=dtype, device=device)
        gt_m = torch.cat([gts, torch.zeros_like(gts[:, :1])], dim=-1)
        ris = scenario.ris.geometry()
        radio = scenario.radio
        return cls(
            scenario=scenario, dtype=dtype, device=device, gt_m=gt_m,
            ma_offsets_m=torch.tensor(scenario.antenna.offsets_m, dtype=dtype, device=device),
            g_rg=ris_link(gt_m, ris, radio.wavelength_m, radio.xi), ris=ris,
            rotor=scenario.uavs.rotor.params(),
        )

    def positions_m(self, cells: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """M1, M2: ``[..., 2]`` cells and ``[...]`` levels -> ``[..., 3]`` positions in metres."""
        g = self.scenario.grid
        return uav_positions_m(cells, levels, g.cell_m, g.level_m, self.dtype)

    def uav_links(self, centres_m: torch.Tensor, ma: torch.Tensor) -> UavLinks:
        """M8, M11: antennas and UAV-RIS channels from UAV centres ``[..., J, 3]`` and MA indices ``[..., J]``."""
        radio = self.scenario.radio
        antenna = antenna_positions_m(centres_m, self.ma_offsets_m, ma)                   # M8
        return UavLinks(antenna, ris_link(antenna, self.ris, radio.wavelength_m, radio.xi))  # M11

    def served_link(self, uavs: UavLinks, reflection: Reflection, served_gt: torch.Tensor) -> ServedLink:
        """M9..M13: each UAV's link to the scheduled GT, from the fleet's state at the slot's end.

        Args:
            uavs: the fleet's antennas and UAV-RIS channels (``uav_links``), ``[..., J]``.
            reflection: the RIS reflection the fleet's recommendations produce (M12).
            served_gt: ``[...]`` scheduled GT index (M16).

        Returns:
            The ``ServedLink`` (each field ``[..., J]``).
        """
        sc = self.scenario
        radio = sc.radio
        p_los, distance = direct_link_geometry(uavs.antenna_m, self.gt_m[served_gt].unsqueeze(-2), radio.los_a,
                                               radio.los_b)                                            # M9
        h = cascaded_amplitude(self.g_rg.select(served_gt), reflection, uavs.g_ur, sc.ris.amplitude)  # M13
        return ServedLink(p_los, distance, h)

    def served_rate_bps(self, uavs: UavLinks, reflection: Reflection, served_gt: torch.Tensor) -> torch.Tensor:
        """M9..M15: the rate ``[...]`` bit/s of the scheduled GT (arguments as ``served_link``).

        Only the scheduled GT's rate is computed, since c_k = 0 for every other GT (M15, M16).
        """
        link = self.served_link(uavs, reflection, served_gt)
        radio, fleet = self.scenario.radio, self.scenario.uavs
        gain = gt_gain(link.p_los, link.distance_m, link.cascaded, radio.xi)          # M10, M14
        return rate_bps(gain, fleet.tx_power_w, radio.bandwidth_hz, radio.noise_psd_w_per_hz)  # M15
