"""Scenario families: the typed schema of a family TOML (sagin-family/1), loading by name or path, inheritance.

A family is data only: fixed parameters plus the rules that draw an instance (GT layout, start
formation, demands). A family may name a ``base`` family and override some keys; the merged table
is validated as a whole, so an ablation differs from its base in exactly the keys it states.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from annotated_types import Ge, Le, Len
from pydantic import NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt

from ..errors import ScenarioError, validate_model
from .model import XYZ, Cell, Grid, Rotor, StrictModel

FAMILY_FORMAT = "sagin-family/1"
FAMILY_DIR = Path(__file__).resolve().parent.parent / "families"
"""Where the shipped family TOMLs are (``scenarios/`` in the repository, linked into the package)."""


class StartSpec(StrictModel):
    """Start formation: UAVs fill a block of ``columns`` per row from ``cell``, ``spacing_cells`` apart."""

    cell: Cell
    level: PositiveInt
    spacing_cells: NonNegativeInt
    columns: PositiveInt


class UavSpec(StrictModel):
    """The fleet of a family."""

    count: PositiveInt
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

    count: PositiveInt
    layout: Literal["uniform", "clustered"]
    margin_m: NonNegativeFloat
    sites: PositiveInt = 1
    site_radius_m: NonNegativeFloat = 0.0
    site_box_m: Annotated[list[float], Len(4, 4)] | None = None
    demand: DemandSpec


class RisSpec(StrictModel):
    """The RIS: reference element position, array size, spacing in wavelengths, amplitude a_RIS."""

    position_m: XYZ
    rows: PositiveInt
    cols: PositiveInt
    spacing_wavelengths: PositiveFloat
    amplitude: Annotated[float, Ge(0.0), Le(1.0)]


class AntennaSpec(StrictModel):
    """The MA grid: ``points_per_side``^2 positions, ``spacing_wavelengths`` apart (M8)."""

    points_per_side: PositiveInt
    spacing_wavelengths: PositiveFloat


class RadioSpec(StrictModel):
    """Radio constants; ``xi`` is linear, or ``"free_space"`` for (lambda / 4 pi)^2."""

    bandwidth_hz: PositiveFloat
    noise_psd_dbm_per_hz: float
    wavelength_m: PositiveFloat
    xi: PositiveFloat | Literal["free_space"]
    los_a: PositiveFloat
    los_b: PositiveFloat


class FamilySpec(StrictModel):
    """One scenario family (sagin-family/1)."""

    format: Literal["sagin-family/1"]
    name: str
    base: str | None = None
    description: str
    slots: PositiveInt
    comm_radius_m: NonNegativeFloat
    grid: Grid
    uavs: UavSpec
    gts: GtSpec
    ris: RisSpec
    antenna: AntennaSpec
    radio: RadioSpec


@dataclass(frozen=True)
class Family:
    """A loaded family: its validated spec, where it came from, and the seed stream of its instances."""

    spec: FamilySpec
    source: str
    stream: str
    """Root of the ``base`` chain: an ablation draws the same instances as the family it ablates."""


def family_names() -> list[str]:
    """Names of the families shipped with the package, sorted."""
    return sorted(p.stem for p in FAMILY_DIR.glob("*.toml"))


def _read_toml(name_or_path: str) -> tuple[dict[str, Any], str]:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        source = str(path)
        text = path.read_text(encoding="utf-8")
    else:
        if name_or_path not in family_names():
            raise ScenarioError(name_or_path, "family", f"unknown family; known: {', '.join(family_names())}")
        source = f"scenarios/{name_or_path}.toml"
        text = (FAMILY_DIR / f"{name_or_path}.toml").read_text(encoding="utf-8")
    try:
        return tomllib.loads(text), source
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(source, "<toml>", f"not valid TOML: {err}") from None


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive table merge: keys in ``override`` replace those of ``base``; sub-tables merge."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _resolve_raw(name_or_path: str, seen: tuple[str, ...] = ()) -> tuple[dict[str, Any], str, str]:
    """The merged raw table of a family, its source label, and its seed-stream root name."""
    raw, source = _read_toml(name_or_path)
    base = raw.get("base")
    if base is None:
        return raw, source, str(raw.get("name", name_or_path))
    if not isinstance(base, str):
        raise ScenarioError(source, "base", f"must be a family name (got {base!r})")
    if base in seen:
        raise ScenarioError(source, "base", f"inheritance cycle: {' -> '.join((*seen, base))}")
    base_raw, _, stream = _resolve_raw(base, (*seen, str(raw.get("name", name_or_path))))
    base_raw = {k: v for k, v in base_raw.items() if k not in ("base", "name", "description")}
    return _merge(base_raw, raw), source, stream


def load_family(name_or_path: str) -> Family:
    """Load a shipped family by name, or a family TOML by path; validated strictly."""
    raw, source, stream = _resolve_raw(name_or_path)
    spec = validate_model(FamilySpec, raw, source, ScenarioError)
    if Path(name_or_path).suffix != ".toml" and spec.name != name_or_path:
        raise ScenarioError(source, "name", f"is {spec.name!r} but the file is {name_or_path}.toml")
    _check_family(spec, source)
    return Family(spec, source, stream)


def _check_family(spec: FamilySpec, source: str) -> None:
    """Rules of the generator keys (the resolved instance is checked again as a whole)."""
    d = spec.gts.demand
    if d.low_bits > d.high_bits:
        raise ScenarioError(source, "gts.demand.low_bits", f"{d.low_bits} > high_bits {d.high_bits}")
    if spec.gts.site_box_m is not None:
        x0, y0, x1, y1 = spec.gts.site_box_m
        if x0 > x1 or y0 > y1:
            raise ScenarioError(source, "gts.site_box_m", "must be [x_min, y_min, x_max, y_max] with min <= max")
    width = (spec.grid.nx - 1) * spec.grid.cell_m
    height = (spec.grid.ny - 1) * spec.grid.cell_m
    if 2 * spec.gts.margin_m > min(width, height):
        raise ScenarioError(source, "gts.margin_m", f"{spec.gts.margin_m} m leaves no room in a "
                            f"{width} x {height} m area")
