"""Scenario families: the typed schema of a family TOML (sagin-family/1), loading by name or path, inheritance.

A family is data only: fixed parameters plus the rules that draw an instance (GT layout, start
formation, demands). A family may name a ``base`` family and override some keys; the merged table
is validated as a whole, so an ablation differs from its base in exactly the keys it states.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from annotated_types import Ge, Le, Len
from pydantic import NonNegativeFloat, PositiveFloat

from ..errors import ScenarioError, validate_model
from ..strictjson import read_text
from ..units import dbm_to_w
from .model import (
    MAX_CELLS,
    MAX_GRID_SIDE,
    MAX_GTS,
    NAME_PATTERN,
    XYZ,
    Cell,
    Grid,
    Level,
    Name,
    RisSide,
    Rotor,
    SlotCount,
    StrictModel,
    UavCount,
    check_grid,
)
from .size import JobSize, check_job_size, job_size

FAMILY_FORMAT = "sagin-family/1"
MAX_AREA_SIDE_M = 1e7
"""Largest area side a family may draw GTs over (10,000 km: far beyond any UAV mission)."""
FAMILY_DIR = Path(__file__).resolve().parent.parent / "families"
"""Where the shipped family TOMLs are (``scenarios/`` in the repository, linked into the package)."""


class StartSpec(StrictModel):
    """Start formation: UAVs fill a block of ``columns`` per row from ``cell``, ``spacing_cells`` apart."""

    cell: Cell
    level: Level
    spacing_cells: Annotated[int, Ge(0), Le(MAX_GRID_SIDE)]
    columns: UavCount


class UavSpec(StrictModel):
    """The fleet of a family."""

    count: UavCount
    start: StartSpec
    final_cell: Cell | None = None
    final_required: bool
    vmax_h_mps: PositiveFloat
    vmax_v_mps: PositiveFloat
    slot_min_s: PositiveFloat
    slot_max_s: PositiveFloat
    tx_power_w: PositiveFloat
    rotor: Rotor


class DemandSpec(StrictModel):
    """Per-GT demand D_k drawn uniformly from [low_bits, high_bits] (equal bounds: a fixed demand)."""

    low_bits: NonNegativeFloat
    high_bits: NonNegativeFloat


class GtSpec(StrictModel):
    """How GTs are placed: ``uniform`` over the area, or ``clustered`` around incident sites."""

    count: Annotated[int, Ge(1), Le(MAX_GTS)]
    layout: Literal["uniform", "clustered"]
    margin_m: NonNegativeFloat
    sites: Annotated[int, Ge(1), Le(MAX_GTS)] = 1
    site_radius_m: NonNegativeFloat = 0.0
    site_box_m: Annotated[list[float], Len(4, 4)] | None = None
    demand: DemandSpec


class RisSpec(StrictModel):
    """The RIS: reference element position, array size, spacing in wavelengths, amplitude a_RIS."""

    position_m: XYZ
    rows: RisSide
    cols: RisSide
    spacing_wavelengths: PositiveFloat
    amplitude: Annotated[float, Ge(0.0), Le(1.0)]


class AntennaSpec(StrictModel):
    """The MA grid: ``points_per_side``^2 positions, ``spacing_wavelengths`` apart (M8)."""

    points_per_side: Annotated[int, Ge(1), Le(64)]
    spacing_wavelengths: PositiveFloat


class RadioSpec(StrictModel):
    """Radio constants; ``xi`` is linear, or ``"free_space"`` for (lambda / 4 pi)^2."""

    bandwidth_hz: PositiveFloat
    noise_psd_dbm_per_hz: float
    wavelength_m: PositiveFloat
    xi: PositiveFloat | Literal["free_space"]
    los_a: PositiveFloat
    los_b: PositiveFloat


class CellSpec(StrictModel):
    """M25 cells of a family: its GTs split into ``count`` cells of equal size by position, one RIS at each cell's
    GT centroid (``cells.split_into_cells`` with ``balanced``); the family's ``ris.position_m`` is replaced."""

    count: Annotated[int, Ge(1), Le(MAX_CELLS)]


class FamilySpec(StrictModel):
    """One scenario family (sagin-family/1)."""

    format: Literal["sagin-family/1"]
    name: Name
    base: str | None = None
    description: str
    slots: SlotCount
    comm_radius_m: NonNegativeFloat
    grid: Grid
    uavs: UavSpec
    gts: GtSpec
    ris: RisSpec
    antenna: AntennaSpec
    radio: RadioSpec
    cells: CellSpec | None = None
    """M25: absent, one cell (the paper's model)."""
    job_size_cap: Literal["family", "oracles"] = "family"
    """``family``: a family whose estimated job (``size``) exceeds the cap is refused when it is read; ``oracles``:
    it loads (for the bound, the heuristics and the policies, which need a fraction of it) and the oracles refuse
    each job of it that exceeds the cap (the scaling series, ``scenarios/scaling``)."""


@dataclass(frozen=True)
class Family:
    """A loaded family: its validated spec, where it came from, and the seed stream of its instances."""

    spec: FamilySpec
    source: str
    stream: str
    """Root of the ``base`` chain: an ablation draws the same instances as the family it ablates."""


def family_job_size(spec: FamilySpec) -> JobSize:
    """``size.job_size`` of the family's instances (every instance of a family has the same sizes)."""
    return job_size(spec.uavs.count, spec.gts.count, spec.slots, spec.ris.rows * spec.ris.cols,
                    spec.antenna.points_per_side ** 2)


def family_names() -> list[str]:
    """Names of the families shipped with the package, sorted."""
    return sorted(p.stem for p in FAMILY_DIR.glob("*.toml"))


def _read_toml(name_or_path: str, referrer: tuple[str, str] | None = None) -> tuple[dict[str, Any], str]:
    """The raw table of a family TOML (by path) or a shipped family (by name).

    ``referrer`` is (source, key) of the file that names this family, for the error message.
    """
    path = Path(name_or_path)
    if path.suffix == ".toml":
        source = str(path)
        if referrer is not None and not path.is_absolute():   # a base path is relative to the file naming it
            path = Path(referrer[0]).parent / path
            source = str(path)
    else:
        if name_or_path not in family_names():
            where, key = referrer or (name_or_path, "family")
            raise ScenarioError(where, key, f"unknown family {name_or_path!r}; known: {', '.join(family_names())}")
        source = f"scenarios/{name_or_path}.toml"
        path = FAMILY_DIR / f"{name_or_path}.toml"
    text = read_text(path, ScenarioError)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(source, "<toml>", f"not valid TOML: {err}") from None
    except RecursionError:
        raise ScenarioError(source, "<toml>", "nested too deeply") from None
    name = raw.get("name")
    if isinstance(name, str) and not re.fullmatch(NAME_PATTERN, name):
        raise ScenarioError(source, "name", f"{name!r} is not a family name (letters, digits, _ and -, at most 64, "
                            "starting with a letter or digit; it names result files)")
    return raw, source


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive table merge: keys in ``override`` replace those of ``base``; sub-tables merge."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _resolve_raw(name_or_path: str, seen: tuple[Path, ...] = (),
                 referrer: tuple[str, str] | None = None) -> tuple[dict[str, Any], str, str]:
    """The merged raw table of a family, its source label, and its seed-stream root name.

    ``seen`` holds the resolved paths of the files already in the ``base`` chain: a file that is its own
    ancestor, by whatever name or path it is reached, is an inheritance cycle."""
    raw, source = _read_toml(name_or_path, referrer)
    here = _family_path(source).resolve()
    if here in seen:
        where, key = referrer or (source, "base")
        chain = " -> ".join(str(p) for p in (*seen, here))
        raise ScenarioError(where, key, f"inheritance cycle: {chain}")
    base = raw.get("base")
    if base is None:
        return raw, source, str(raw.get("name", name_or_path))
    if not isinstance(base, str):
        raise ScenarioError(source, "base", f"must be a family name or a .toml path (got {base!r})")
    base_raw, _, stream = _resolve_raw(base, (*seen, here), (source, "base"))
    base_raw = {k: v for k, v in base_raw.items() if k not in ("base", "name", "description")}
    return _merge(base_raw, raw), source, stream


def _family_path(source: str) -> Path:
    """The file behind a source label (``scenarios/NAME.toml`` labels a shipped family)."""
    shipped = source.removeprefix("scenarios/")
    return FAMILY_DIR / shipped if shipped != source else Path(source)


def load_family(name_or_path: str) -> Family:
    """Load a shipped family by name, or a family TOML by path; validated strictly."""
    raw, source, stream = _resolve_raw(name_or_path)
    family = family_from_dict(raw, source, stream)
    if Path(name_or_path).suffix != ".toml" and family.spec.name != name_or_path:
        raise ScenarioError(source, "name", f"is {family.spec.name!r} but the file is {name_or_path}.toml")
    return family


def family_from_dict(raw: dict[str, Any], source: str, stream: str) -> Family:
    """Validate a merged family table (sagin-family/1) strictly."""
    spec = validate_model(FamilySpec, raw, source, ScenarioError)
    _check_family(spec, source)
    return Family(spec, source, stream)


def _check_family(spec: FamilySpec, source: str) -> None:
    """Rules of the generator keys (the resolved instance is checked again as a whole); the job size first, so an
    instance too large to run is refused before anything of its size is drawn."""
    check_job_size(family_job_size(spec), source, "<sizes>", spec.job_size_cap)
    d = spec.gts.demand
    if d.low_bits > d.high_bits:
        raise ScenarioError(source, "gts.demand.low_bits", f"{d.low_bits} > high_bits {d.high_bits}")
    if spec.gts.site_box_m is not None:
        x0, y0, x1, y1 = spec.gts.site_box_m
        if x0 > x1 or y0 > y1:
            raise ScenarioError(source, "gts.site_box_m", "must be [x_min, y_min, x_max, y_max] with min <= max")
    g = spec.grid
    check_grid(g, source)
    width, height = (g.nx - 1) * g.cell_m, (g.ny - 1) * g.cell_m
    if max(width, height) > MAX_AREA_SIDE_M:
        raise ScenarioError(source, "grid.cell_m", f"the area ({width:.3g} x {height:.3g} m) exceeds "
                            f"{MAX_AREA_SIDE_M:.0e} m a side")
    if 2 * spec.gts.margin_m > min(width, height):
        raise ScenarioError(source, "gts.margin_m", f"{spec.gts.margin_m} m leaves no room in a "
                            f"{width} x {height} m area")
    start, count = spec.uavs.start, spec.uavs.count
    far_x = start.cell[0] + start.spacing_cells * (min(count, start.columns) - 1)
    far_y = start.cell[1] + start.spacing_cells * ((count - 1) // start.columns)
    if min(start.cell) < 0 or far_x >= g.nx or far_y >= g.ny:
        raise ScenarioError(source, "uavs.start", f"the {count}-UAV block from cell {start.cell} ({start.columns} "
                            f"per row, {start.spacing_cells} cells apart) reaches cell ({far_x}, {far_y}), off the "
                            f"{g.nx} x {g.ny} grid")
    if not g.level_min <= start.level <= g.level_max:
        raise ScenarioError(source, "uavs.start.level", f"level {start.level} outside [{g.level_min}, {g.level_max}]")
    if spec.cells is not None and spec.cells.count > spec.gts.count:
        raise ScenarioError(source, "cells.count", f"{spec.cells.count} cells for {spec.gts.count} GTs: at most one "
                            "cell per GT")
    final = spec.uavs.final_cell
    if final is not None and not (0 <= final[0] < g.nx and 0 <= final[1] < g.ny):
        raise ScenarioError(source, "uavs.final_cell", f"cell {final} is off the {g.nx} x {g.ny} grid")
    try:
        noise = dbm_to_w(spec.radio.noise_psd_dbm_per_hz)
    except OverflowError:
        noise = math.inf
    if not (math.isfinite(noise) and noise > 0):
        raise ScenarioError(source, "radio.noise_psd_dbm_per_hz", f"{spec.radio.noise_psd_dbm_per_hz} dBm/Hz is not a "
                            "representable power density")
