"""The resolved scenario instance (public format sagin-scenario/1): typed, strict, complete, SI.

A ``Scenario`` holds everything the model (M1..M27) needs, with nothing left to defaults. It is
what a family TOML resolves to for one instance, and what a user can hand over as a JSON file.
Reading is strict: unknown keys, wrong types, NaN or infinity, and inconsistent values are a
``ScenarioError`` that names the file and the key.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from annotated_types import Ge, Le, Len
from pydantic import BaseModel, ConfigDict, NonNegativeFloat, PositiveFloat, StringConstraints, field_validator

from ..errors import ScenarioError, validate_model
from ..strictjson import read_json
from .size import JobSize, check_job_size, job_size

if TYPE_CHECKING:     # the physics (torch) is imported where it is used: a scenario's file reads without it
    from ..physics.energy import RotorParams
    from ..physics.ris import RisGeometry

SCENARIO_FORMAT = "sagin-scenario/1"

MAX_GRID_SIDE = 100_000
"""Most cells along one axis (and most height levels)."""
MAX_UAVS = 1024
MAX_GTS = 100_000
MAX_SLOTS = 100_000
MAX_RIS_SIDE = 1024
"""Most RIS elements along one axis."""
MAX_MA_POSITIONS = 4096
MAX_CELLS = 4096
"""Most cells (M25)."""
MAX_INSTANCE = 2**31 - 1
"""Largest instance number (and seed) the tools accept."""
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
"""A family name: a letter or digit, then up to 63 letters, digits, ``_`` or ``-`` (it names files: no ``/``, ``.``)."""
MAX_EXTRA_DEPTH = 16
"""Deepest nesting of a scenario's free-form ``extra`` table."""

GridSide = Annotated[int, Ge(1), Le(MAX_GRID_SIDE)]
Level = Annotated[int, Ge(1), Le(MAX_GRID_SIDE)]
UavCount = Annotated[int, Ge(1), Le(MAX_UAVS)]
SlotCount = Annotated[int, Ge(1), Le(MAX_SLOTS)]
RisSide = Annotated[int, Ge(1), Le(MAX_RIS_SIDE)]
Cell = Annotated[list[int], Len(2, 2)]
XY = Annotated[list[float], Len(2, 2)]
XYZ = Annotated[list[float], Len(3, 3)]
Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN)]
InstanceNumber = Annotated[int, Ge(0), Le(MAX_INSTANCE)]


def check_plain_data(value: object, depth: int = 0) -> None:
    """``value`` must be JSON data: finite numbers, strings, booleans, null, lists and string-keyed tables, at most
    ``MAX_EXTRA_DEPTH`` deep. Raises ``ValueError`` (pydantic reports it with the key)."""
    if depth > MAX_EXTRA_DEPTH:
        raise ValueError(f"nested deeper than {MAX_EXTRA_DEPTH} levels")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"holds {value}; numbers must be finite")
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"key {key!r} is not a string")
            check_plain_data(item, depth + 1)
    elif isinstance(value, list):
        for item in value:
            check_plain_data(item, depth + 1)
    elif value is not None and not isinstance(value, (str, int, float)):
        raise ValueError(f"holds a {type(value).__name__}, which is not JSON data")


class StrictModel(BaseModel):
    """Base of every file schema: unknown keys, type coercion, NaN and infinity are refused."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Grid(StrictModel):
    """M1, M2: the horizontal grid and the height levels."""

    nx: GridSide
    ny: GridSide
    cell_m: PositiveFloat
    level_m: PositiveFloat
    level_min: Level
    level_max: Level


class Rotor(StrictModel):
    """M6 rotor constants."""

    P0_w: PositiveFloat
    P1_w: PositiveFloat
    P2_w_per_mps: NonNegativeFloat
    U_tip_mps: PositiveFloat
    v0_mps: PositiveFloat
    d0: NonNegativeFloat
    s: NonNegativeFloat
    rho_kg_m3: PositiveFloat
    G_m2: PositiveFloat

    def params(self) -> RotorParams:
        """The physics-layer view of these constants."""
        from ..physics.energy import RotorParams

        return RotorParams(**self.model_dump())


class Uavs(StrictModel):
    """The fleet: start and final positions, kinematic limits (C3, C4, C6), power."""

    count: UavCount
    start_cells: list[Cell]
    start_levels: list[int]
    final_cells: list[Cell] | None
    final_required: bool
    vmax_h_mps: PositiveFloat
    vmax_v_mps: PositiveFloat
    slot_min_s: PositiveFloat
    slot_max_s: PositiveFloat
    tx_power_w: PositiveFloat
    rotor: Rotor


class Gts(StrictModel):
    """Ground terminals on the ground plane and their demands D_k (C2)."""

    positions_m: Annotated[list[XY], Len(1, MAX_GTS)]
    demand_bits: list[NonNegativeFloat]


class Ris(StrictModel):
    """M11: the RIS reference element position, array layout and reflection amplitude a_RIS."""

    position_m: XYZ
    rows: RisSide
    cols: RisSide
    row_spacing_m: PositiveFloat
    col_spacing_m: PositiveFloat
    amplitude: Annotated[float, Ge(0.0), Le(1.0)]

    def geometry(self) -> RisGeometry:
        """The physics-layer view of the array."""
        from ..physics.ris import RisGeometry

        return RisGeometry(tuple(self.position_m), self.rows, self.cols,  # type: ignore[arg-type]
                           self.row_spacing_m, self.col_spacing_m)


class Cells(StrictModel):
    """M25: the GTs split into C cells, each with its own RIS (same element grid as ``ris``) and sub-band."""

    gt_cells: list[Annotated[int, Ge(0), Le(MAX_CELLS - 1)]]
    """c(k), the cell of each GT, in 0..C-1 (K entries)."""
    ris_positions_m: Annotated[list[XYZ], Len(1, MAX_CELLS)]
    """r_c, each cell's RIS reference element, metres (C entries; the first is ``ris.position_m``)."""


class Antenna(StrictModel):
    """M8: the movable antenna's Q offsets from the UAV centre."""

    offsets_m: Annotated[list[XY], Len(1, MAX_MA_POSITIONS)]


class Radio(StrictModel):
    """M9, M10, M15: carrier, path loss, blockage constants, bandwidth and noise."""

    bandwidth_hz: PositiveFloat
    noise_psd_w_per_hz: PositiveFloat
    wavelength_m: PositiveFloat
    xi: PositiveFloat
    los_a: PositiveFloat
    los_b: PositiveFloat


class Scenario(StrictModel):
    """One resolved scenario instance (sagin-scenario/1). See docs/formats.md."""

    format: Literal["sagin-scenario/1"]
    family: Name
    instance: InstanceNumber
    slots: SlotCount
    grid: Grid
    uavs: Uavs
    gts: Gts
    ris: Ris
    antenna: Antenna
    radio: Radio
    comm_radius_m: NonNegativeFloat
    cells: Cells | None = None
    """M25 cells; absent: one cell, every GT served through ``ris`` (the paper's model)."""
    extra: dict[str, Any] | None = None

    @field_validator("extra")
    @classmethod
    def _extra_is_plain_data(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        check_plain_data(value)
        return value

    @property
    def num_uavs(self) -> int:
        """J."""
        return self.uavs.count

    @property
    def num_gts(self) -> int:
        """K."""
        return len(self.gts.positions_m)

    @property
    def num_slots(self) -> int:
        """N."""
        return self.slots

    @property
    def num_ris_elements(self) -> int:
        """M = M_r * M_c."""
        return self.ris.rows * self.ris.cols

    @property
    def num_ma_positions(self) -> int:
        """Q."""
        return len(self.antenna.offsets_m)

    @property
    def num_cells(self) -> int:
        """C (M25): 1 without a ``cells`` table."""
        return 1 if self.cells is None else len(self.cells.ris_positions_m)

    @property
    def gt_cells(self) -> list[int]:
        """c(k) for each GT (M25), all 0 without a ``cells`` table."""
        return [0] * self.num_gts if self.cells is None else list(self.cells.gt_cells)

    @property
    def ris_positions_m(self) -> list[list[float]]:
        """r_c for each cell (M25), ``[C, 3]`` metres: ``[ris.position_m]`` without a ``cells`` table."""
        return [list(self.ris.position_m)] if self.cells is None else [list(p) for p in self.cells.ris_positions_m]

    def to_json_dict(self) -> dict[str, Any]:
        """The sagin-scenario/1 document (``cells`` and ``extra`` only when present)."""
        absent = {key for key in ("cells", "extra") if getattr(self, key) is None}
        return self.model_dump(mode="json", exclude_none=False, exclude=absent)


def check_grid(g: Grid, source: str) -> None:
    """The level range must not be empty."""
    if g.level_min > g.level_max:
        raise ScenarioError(source, "grid.level_min",
                            f"level range is empty: level_min {g.level_min} > level_max {g.level_max}")


def check_consistency(sc: Scenario, source: str) -> Scenario:
    """Cross-field rules that a type check cannot express; the first broken rule is a ``ScenarioError``."""
    import torch

    from ..physics.energy import propulsion_power_w

    def fail(key: str, message: str) -> None:
        raise ScenarioError(source, key, message)

    g, u = sc.grid, sc.uavs
    check_grid(g, source)
    if u.slot_min_s > u.slot_max_s:
        fail("uavs.slot_min_s", f"slot range is empty: slot_min_s {u.slot_min_s} > slot_max_s {u.slot_max_s}")
    if g.cell_m / u.vmax_h_mps > u.slot_max_s:
        fail("uavs.vmax_h_mps", f"one cell ({g.cell_m} m) at vmax_h_mps {u.vmax_h_mps} takes "
             f"{g.cell_m / u.vmax_h_mps:.6g} s > slot_max_s {u.slot_max_s} (M4)")
    if g.level_m / u.vmax_v_mps > u.slot_max_s:
        fail("uavs.vmax_v_mps", f"one level ({g.level_m} m) at vmax_v_mps {u.vmax_v_mps} takes "
             f"{g.level_m / u.vmax_v_mps:.6g} s > slot_max_s {u.slot_max_s} (M4)")
    for name, values in (("start_cells", u.start_cells), ("start_levels", u.start_levels)):
        if len(values) != u.count:
            fail(f"uavs.{name}", f"has {len(values)} entries but uavs.count is {u.count}")
    for j, (ix, iy) in enumerate(u.start_cells):
        if not (0 <= ix < g.nx and 0 <= iy < g.ny):
            fail(f"uavs.start_cells[{j}]", f"cell ({ix}, {iy}) is off the {g.nx} x {g.ny} grid")
    for j, h in enumerate(u.start_levels):
        if not (g.level_min <= h <= g.level_max):
            fail(f"uavs.start_levels[{j}]", f"level {h} outside [{g.level_min}, {g.level_max}]")
    if u.final_required and u.final_cells is None:
        fail("uavs.final_required", "is true but uavs.final_cells is null")
    if u.final_cells is not None:
        if len(u.final_cells) != u.count:
            fail("uavs.final_cells", f"has {len(u.final_cells)} entries but uavs.count is {u.count}")
        for j, (fx, fy) in enumerate(u.final_cells):
            if not (0 <= fx < g.nx and 0 <= fy < g.ny):
                fail(f"uavs.final_cells[{j}]", f"cell ({fx}, {fy}) is off the {g.nx} x {g.ny} grid")
            sx, sy = u.start_cells[j]
            moves = abs(fx - sx) + abs(fy - sy)
            if u.final_required and moves > sc.slots:
                fail(f"uavs.final_cells[{j}]", f"unreachable: needs {moves} moves from the start but there are "
                     f"{sc.slots} slots (M20)")
    try:
        peak = float(propulsion_power_w(torch.tensor(u.vmax_h_mps, dtype=torch.float64),
                                        torch.tensor(u.vmax_v_mps, dtype=torch.float64), u.rotor.params()))
    except OverflowError:
        peak = math.inf
    if not math.isfinite(peak):
        fail("uavs.rotor", "the propulsion power (M6) at the speed limits is not a finite number")
    _check_link_budget(sc, fail)
    if len(sc.gts.demand_bits) != sc.num_gts:
        fail("gts.demand_bits", f"has {len(sc.gts.demand_bits)} entries but there are {sc.num_gts} GTs")
    xr, yr, zr = sc.ris.position_m
    if zr <= 0.0:
        fail("ris.position_m[2]", f"RIS height {zr} m must be above the ground (GTs are at z = 0)")
    _check_ris_not_reachable(sc, fail, "ris.position_m", xr, yr, zr)
    if sc.cells is not None:
        _check_cells(sc, sc.cells, fail)
    return sc


def _check_cells(sc: Scenario, cells: Cells, fail: Any) -> None:
    """M25: one cell per GT, in range, no empty cell, cell 0's RIS the scenario's ``ris``, every RIS above the ground
    and off the reachable antenna positions."""
    count = len(cells.ris_positions_m)
    if len(cells.gt_cells) != sc.num_gts:
        fail("cells.gt_cells", f"has {len(cells.gt_cells)} entries but there are {sc.num_gts} GTs")
    for k, c in enumerate(cells.gt_cells):
        if c >= count:
            fail(f"cells.gt_cells[{k}]", f"cell {c} does not exist: cells.ris_positions_m lists {count} cells")
    empty = sorted(set(range(count)) - set(cells.gt_cells))
    if empty:
        fail("cells.gt_cells", f"cell {empty[0]} has no GT (every cell listed in cells.ris_positions_m needs one)")
    if list(cells.ris_positions_m[0]) != list(sc.ris.position_m):
        fail("cells.ris_positions_m[0]", f"is {cells.ris_positions_m[0]} but must equal ris.position_m "
             f"{sc.ris.position_m} (cell 0's RIS is the scenario's ris)")
    for c, (xr, yr, zr) in enumerate(cells.ris_positions_m):
        if zr <= 0.0:
            fail(f"cells.ris_positions_m[{c}][2]", f"RIS height {zr} m must be above the ground (GTs are at z = 0)")
        _check_ris_not_reachable(sc, fail, f"cells.ris_positions_m[{c}]", xr, yr, zr)


def _check_link_budget(sc: Scenario, fail: Any) -> None:
    """The direct link's SNR and rate (M10, M15) at the closest a UAV can be to a GT (straight above it at the lowest
    level) must be finite numbers: radio values that overflow float64 there leave every score undefined."""
    r = sc.radio
    closest_m = sc.grid.level_min * sc.grid.level_m
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        snr = np.float64(sc.uavs.tx_power_w) * r.xi / closest_m**2 / (np.float64(r.bandwidth_hz) * r.noise_psd_w_per_hz)
        rate = r.bandwidth_hz * np.log2(1.0 + snr)
    if not (np.isfinite(snr) and np.isfinite(rate)):
        fail("radio.xi", f"with tx_power_w {sc.uavs.tx_power_w}, bandwidth_hz {r.bandwidth_hz} and noise "
             f"{r.noise_psd_w_per_hz} W/Hz, the SNR {closest_m:.6g} m above a GT overflows float64 (M10, M15)")


def _check_ris_not_reachable(sc: Scenario, fail: Any, key: str, xr: float, yr: float, zr: float) -> None:
    """A UAV antenna exactly at the RIS reference element would make d_ur = 0 (M11): refuse such a scenario."""
    g = sc.grid
    for q, (dx, dy) in enumerate(sc.antenna.offsets_m):
        ix, iy, h = (xr - dx) / g.cell_m, (yr - dy) / g.cell_m, zr / g.level_m
        if not all(math.isfinite(v) and abs(v - round(v)) < 1e-9 for v in (ix, iy, h)):
            continue
        ix, iy, h = round(ix), round(iy), round(h)
        if not (0 <= ix < g.nx and 0 <= iy < g.ny and g.level_min <= h <= g.level_max):
            continue
        for j, (sx, sy) in enumerate(sc.uavs.start_cells):
            if abs(ix - sx) + abs(iy - sy) <= sc.slots and abs(h - sc.uavs.start_levels[j]) <= sc.slots:
                fail(key, f"UAV {j} can reach the RIS reference element with MA position {q} "
                     "(distance 0): move the RIS off the reachable cell centres and levels")


def scenario_from_dict(data: object, source: str, job_size_cap: str = "family") -> Scenario:
    """Validate a sagin-scenario/1 document (types, then consistency, then the job size, ``check_job_size``:
    ``job_size_cap`` ``oracles`` for an instance of a family whose oracles check their own jobs)."""
    sc = check_consistency(validate_model(Scenario, data, source, ScenarioError), source)
    check_job_size(scenario_job_size(sc), source, "<sizes>", job_size_cap)
    return sc


def scenario_job_size(sc: Scenario) -> JobSize:
    """``size.job_size`` of an instance."""
    return job_size(sc.num_uavs, sc.num_gts, sc.num_slots, sc.num_ris_elements, sc.num_ma_positions)


def load_scenario_file(path: str | Path) -> Scenario:
    """Read a sagin-scenario/1 JSON file strictly."""
    return scenario_from_dict(read_json(Path(path), ScenarioError), str(path))


def save_scenario_file(sc: Scenario, path: str | Path) -> None:
    """Write a scenario as sagin-scenario/1 JSON."""
    Path(path).write_text(json.dumps(sc.to_json_dict(), indent=2) + "\n", encoding="utf-8")
