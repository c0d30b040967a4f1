"""One scenario instance as tensors, and the model's slot computations composed from the physics (M1..M17, M25-M27).

``SystemModel`` is the single place where the physics functions are chained together; the
evaluator and the environment both call it, so they cannot disagree. Everything is batched over
leading dimensions (slots for the evaluator, environments for the environment).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from .physics.antenna import antenna_positions_m
from .physics.blockage import direct_link_geometry
from .physics.energy import RotorParams
from .physics.kinematics import uav_positions_m
from .physics.link import gt_gain, rate_bps
from .physics.ris import ArrayLink, Reflection, RisGeometry, cascaded_amplitude, ris_link
from .physics.scheduling import cell_schedule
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
class CellSchedule:
    """M26: who is scheduled in each cell in one slot, and which UAVs vote there."""

    served: torch.Tensor
    """``[..., C]`` scheduled GT of each cell (of a cell without voters: its lowest GT, at rate 0)."""
    members: torch.Tensor
    """``[..., C, J]`` bool, True where UAV j votes in cell c (S_c[n])."""

    @property
    def weights(self) -> torch.Tensor | None:
        """``[..., C, J]`` the M12 averaging weights of each cell's RIS (1 / |S_c| on S_c), None for one cell (the
        plain mean over every UAV, M12 as written)."""
        if self.members.shape[-2] == 1:
            return None
        counts = self.members.sum(dim=-1, keepdim=True).clamp_min(1)
        return self.members / counts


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
    """``[K]`` RIS-GT channels (M11), each GT's to its own cell's RIS (M25), fixed for the instance."""
    ris: RisGeometry
    """The RIS of cell 0 (the only one without cells); ``cell_view`` gives another cell's."""
    rotor: RotorParams
    gt_cells: torch.Tensor
    """``[K]`` int64 cell c(k) of each GT (M25)."""
    cell_ris_m: torch.Tensor
    """``[C, 3]`` each cell's RIS reference element r_c, metres (M25)."""

    @classmethod
    def build(cls, scenario: Scenario, dtype: torch.dtype = torch.float64,
              device: str | torch.device = "cpu") -> SystemModel:
        """Precompute the instance's fixed tensors."""
        device = torch.device(device)
        gts = torch.tensor(scenario.gts.positions_m, dtype=dtype, device=device)
        gt_m = torch.cat([gts, torch.zeros_like(gts[:, :1])], dim=-1)
        ris = scenario.ris.geometry()
        radio = scenario.radio
        gt_cells = torch.tensor(scenario.gt_cells, dtype=torch.int64, device=device)
        cell_ris_m = torch.tensor(scenario.ris_positions_m, dtype=dtype, device=device)
        own_ris = None if scenario.num_cells == 1 else cell_ris_m[gt_cells]                 # M25: each GT's RIS
        return cls(
            scenario=scenario, dtype=dtype, device=device, gt_m=gt_m,
            ma_offsets_m=torch.tensor(scenario.antenna.offsets_m, dtype=dtype, device=device),
            g_rg=ris_link(gt_m, ris, radio.wavelength_m, radio.xi, own_ris), ris=ris,
            rotor=scenario.uavs.rotor.params(), gt_cells=gt_cells, cell_ris_m=cell_ris_m,
        )

    @property
    def num_cells(self) -> int:
        """C (M25)."""
        return self.cell_ris_m.shape[0]

    def cell_view(self, cell: int) -> SystemModel:
        """The model seen from cell ``cell``: its RIS in ``ris`` (so ``uav_links`` links the UAVs to r_c, M25)."""
        if cell == 0:
            return self
        r = self.scenario.ris
        return dataclasses.replace(self, ris=RisGeometry(tuple(self.scenario.ris_positions_m[cell]),  # type: ignore
                                                         r.rows, r.cols, r.row_spacing_m, r.col_spacing_m))

    def schedule(self, votes: torch.Tensor) -> CellSchedule:
        """M26 (M16 with one cell): ``[..., J]`` votes -> each cell's scheduled GT and voters."""
        return CellSchedule(*cell_schedule(votes, self.gt_cells, self.num_cells))

    def positions_m(self, cells: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """M1, M2: ``[..., 2]`` cells and ``[...]`` levels -> ``[..., 3]`` positions in metres."""
        g = self.scenario.grid
        return uav_positions_m(cells, levels, g.cell_m, g.level_m, self.dtype)

    def uav_links(self, centres_m: torch.Tensor, ma: torch.Tensor, cell: torch.Tensor | None = None) -> UavLinks:
        """M8, M11: antennas and UAV-RIS channels from UAV centres ``[..., J, 3]`` and MA indices ``[..., J]``.

        ``cell`` (``[..., J]`` int64) links each UAV to that cell's RIS (M25); None links every UAV to ``ris``."""
        radio = self.scenario.radio
        antenna = antenna_positions_m(centres_m, self.ma_offsets_m, ma)                   # M8
        position = None if cell is None else self.cell_ris_m[cell]
        return UavLinks(antenna, ris_link(antenna, self.ris, radio.wavelength_m, radio.xi, position))  # M11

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

    def served_rate_bps(self, uavs: UavLinks, reflection: Reflection, served_gt: torch.Tensor,
                        members: torch.Tensor | None = None) -> torch.Tensor:
        """M9..M15: the rate ``[...]`` bit/s of the scheduled GT (arguments as ``served_link``; ``members``
        ``[..., J]`` restricts M14's sum to a cell's voters, M27).

        Only the scheduled GT's rate is computed, since c_k = 0 for every other GT (M15, M16).
        """
        link = self.served_link(uavs, reflection, served_gt)
        radio, fleet = self.scenario.radio, self.scenario.uavs
        gain = gt_gain(link.p_los, link.distance_m, link.cascaded, radio.xi, members)  # M10, M14, M27
        return rate_bps(gain, fleet.tx_power_w, radio.bandwidth_hz, radio.noise_psd_w_per_hz)  # M15

    def cell_rates_bps(self, centres_m: torch.Tensor, ma: torch.Tensor, schedule: CellSchedule,
                       reflection: Reflection) -> torch.Tensor:
        """M8..M15 per cell (M27): ``[..., C]`` rate of each cell's scheduled GT, bit/s (0 in a cell without voters).

        Args:
            centres_m: ``[..., J, 3]`` UAV centres at the slot's end, metres.
            ma: ``[..., J]`` MA indices.
            schedule: the slot's ``schedule``.
            reflection: M12 built with ``schedule.weights`` (one theta_bar per cell; the plain mean for one cell).

        With one cell this is ``served_rate_bps`` over the whole fleet, exactly as M14 writes it.
        """
        if self.num_cells == 1:
            fleet = self.uav_links(centres_m, ma)
            return self.served_rate_bps(fleet, reflection, schedule.served[..., 0]).unsqueeze(-1)
        radio = self.scenario.radio
        antenna = antenna_positions_m(centres_m, self.ma_offsets_m, ma).unsqueeze(-3)        # M8 [..., 1, J, 3]
        g_ur = ris_link(antenna, self.ris, radio.wavelength_m, radio.xi, self.cell_ris_m.unsqueeze(-2))  # [..., C, J]
        return self.served_rate_bps(UavLinks(antenna, g_ur), reflection, schedule.served, schedule.members)
