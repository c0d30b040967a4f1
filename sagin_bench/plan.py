"""The public plan (sagin-plan/1): every decision of one episode. Load, validate, save (JSON or .npz).

Reading is strict and never repairs: an unknown or missing key, a wrong dtype or shape, NaN or
infinity, a pickled .npz, or an index that cannot be scored (an MA position or a vote out of range,
a start that is not the scenario's) is a ``PlanError`` naming the file and the key. A plan built in
memory goes through the same checks (``check_plan``) before it is scored. Only regular files of at most
``MAX_FILE_BYTES`` are read, and a .npz member's header is checked before its array is allocated.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import PlanError
from .strictjson import MAX_FILE_BYTES, check_regular_file, parse_json, read_json

if TYPE_CHECKING:
    from .scenario import Scenario

PLAN_FORMAT = "sagin-plan/1"
ARRAY_KEYS: tuple[str, ...] = ("cells", "levels", "slot_s", "ma", "votes", "phases")
INT_KEYS: frozenset[str] = frozenset({"cells", "levels", "ma", "votes"})
OPTIONAL_KEYS: tuple[str, ...] = ("solver", "meta")
NDIM: dict[str, int] = {"cells": 3, "levels": 2, "slot_s": 1, "ma": 2, "votes": 2, "phases": 3}


@dataclass(frozen=True)
class Plan:
    """Every decision of one episode, as arrays (N slots, J UAVs, M RIS elements).

    Position index 0 is the start; slot n (1..N) moves the fleet from index n-1 to index n and its
    per-slot decisions sit at index n-1 of ``slot_s``, ``ma``, ``votes`` and ``phases``.
    """

    cells: np.ndarray
    """``[N+1, J, 2]`` int64 grid cells (i_x, i_y)."""
    levels: np.ndarray
    """``[N+1, J]`` int64 height levels."""
    slot_s: np.ndarray
    """``[N]`` float64 fleet slot durations t[n], seconds."""
    ma: np.ndarray
    """``[N, J]`` int64 MA position indices."""
    votes: np.ndarray
    """``[N, J]`` int64 GT index voted by each UAV."""
    phases: np.ndarray
    """``[N, J, M]`` float64 RIS phase recommendations, radians."""
    solver: str | None = None
    meta: dict[str, Any] | None = field(default=None)

    @property
    def num_slots(self) -> int:
        """N."""
        return int(self.slot_s.shape[0])

    @property
    def num_uavs(self) -> int:
        """J."""
        return int(self.levels.shape[1])

    def to_json_dict(self) -> dict[str, Any]:
        """The sagin-plan/1 document."""
        doc: dict[str, Any] = {"format": PLAN_FORMAT}
        doc.update({key: getattr(self, key).tolist() for key in ARRAY_KEYS})
        if self.solver is not None:
            doc["solver"] = self.solver
        if self.meta is not None:
            doc["meta"] = self.meta
        return doc


def _element(key: str, index: np.ndarray) -> str:
    """``key[i][j]...`` for an element index."""
    return key + "".join(f"[{int(i)}]" for i in index)


_I64 = np.iinfo(np.int64)
_OK, _BOOL, _HUGE = 0, 1, 2
_CLASSIFY = np.frompyfunc(lambda x: _BOOL if (x is True or x is False) else
                          _HUGE if (type(x) is int and not _I64.min <= x <= _I64.max) else _OK, 1, 1)


def _as_array(value: object, key: str, source: str) -> np.ndarray:
    if isinstance(value, list):  # decoded JSON: NumPy would silently turn true / false into 1 / 0
        try:
            objects = np.asarray(value, dtype=object)
        except ValueError:
            raise PlanError(source, key, "must be a rectangular array of numbers (ragged)") from None
        kinds = np.asarray(_CLASSIFY(objects), dtype=np.int8) if objects.size else np.zeros(0, np.int8)
        for kind, message in ((_BOOL, "must be a number, got a boolean"),
                              (_HUGE, "holds an integer beyond the int64 range")):
            if np.any(kinds == kind):
                raise PlanError(source, _element(key, np.argwhere(kinds == kind)[0]), message)
    try:
        arr = np.asarray(value)
    except (ValueError, OverflowError, TypeError):
        raise PlanError(source, key, "must be a rectangular array of numbers (ragged or not numeric)") from None
    if arr.dtype.kind == "u" and arr.size and int(arr.max()) > _I64.max:
        raise PlanError(source, key, "holds an integer beyond the int64 range")
    if arr.dtype.kind == "b" or arr.dtype.kind not in "iuf":
        raise PlanError(source, key, f"must hold numbers, got {arr.dtype} values")
    if arr.ndim != NDIM[key]:
        raise PlanError(source, key, f"must be a {NDIM[key]}-d array, got shape {arr.shape}")
    if key in INT_KEYS:
        if arr.dtype.kind == "f":
            raise PlanError(source, key, "must hold integers, got floating-point values")
        return arr.astype(np.int64, copy=False)
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        raise PlanError(source, _element(key, np.argwhere(~np.isfinite(arr))[0]), "must be finite (NaN or infinity)")
    return arr


def _check_shapes(arrays: dict[str, np.ndarray], source: str) -> None:
    """The arrays must agree with each other on N, J and M."""
    n, j = arrays["slot_s"].shape[0], arrays["levels"].shape[1]
    expected = {"cells": (n + 1, j, 2), "levels": (n + 1, j), "ma": (n, j), "votes": (n, j)}
    if n == 0:
        raise PlanError(source, "slot_s", "a plan needs at least one slot")
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise PlanError(source, key, f"shape {arrays[key].shape} does not match N = {n}, J = {j} "
                            f"(expected {shape})")
    if arrays["phases"].shape[:2] != (n, j):
        raise PlanError(source, "phases", f"shape {arrays['phases'].shape} does not match N = {n}, J = {j}")


def _checked_plan(arrays: dict[str, object], solver: object, meta: object, source: str) -> Plan:
    """The one validation of a plan's content, for loaded documents and in-memory ``Plan``s alike."""
    checked = {key: _as_array(arrays[key], key, source) for key in ARRAY_KEYS}
    _check_shapes(checked, source)
    if solver is not None and not isinstance(solver, str):
        raise PlanError(source, "solver", f"must be a string (got {type(solver).__name__})")
    if meta is not None and not isinstance(meta, dict):
        raise PlanError(source, "meta", f"must be an object (got {type(meta).__name__})")
    return Plan(solver=solver, meta=meta, **checked)


def check_plan(plan: Plan, source: str) -> Plan:
    """Validate a ``Plan`` built in memory exactly as a loaded one (dtypes, shapes, finite values); returns it with
    int64 / float64 arrays. ``evaluate`` calls it on every plan it is given."""
    if not isinstance(plan, Plan):
        raise PlanError(source, "<root>", f"must be a Plan (got {type(plan).__name__})")
    return _checked_plan({key: getattr(plan, key) for key in ARRAY_KEYS}, plan.solver, plan.meta, source)


def plan_from_dict(doc: object, source: str) -> Plan:
    """Validate a sagin-plan/1 document (JSON-decoded or .npz contents) into a ``Plan``."""
    if not isinstance(doc, dict):
        raise PlanError(source, "<root>", "must be a JSON object")
    if doc.get("format") != PLAN_FORMAT:
        raise PlanError(source, "format", f"must be {PLAN_FORMAT!r} (got {doc.get('format')!r})")
    for key in doc:
        if key not in ARRAY_KEYS and key not in OPTIONAL_KEYS and key != "format":
            raise PlanError(source, str(key), "unknown key")
    for key in ARRAY_KEYS:
        if key not in doc:
            raise PlanError(source, key, "missing key")
    return _checked_plan(doc, doc.get("solver"), doc.get("meta"), source)


def check_plan_fits(plan: Plan, scenario: Scenario, source: str) -> None:
    """Refuse a plan that cannot be scored on ``scenario``: wrong N, J, M; indices out of range; another start.

    Out-of-range MA indices (C8) and votes (C1) leave the physics undefined, so they are input
    errors (exit 2) rather than violations; the message names the slot n (1..N) and the UAV.
    """
    n, j, m = scenario.num_slots, scenario.num_uavs, scenario.num_ris_elements
    if plan.num_slots != n:
        raise PlanError(source, "slot_s", f"has {plan.num_slots} slots but the scenario has N = {n}")
    if plan.num_uavs != j:
        raise PlanError(source, "levels", f"has {plan.num_uavs} UAVs but the scenario has J = {j}")
    if plan.phases.shape[2] != m:
        raise PlanError(source, "phases", f"has {plan.phases.shape[2]} phases per UAV but the RIS has M = {m}")
    for key, limit, what, code in (("ma", scenario.num_ma_positions, "MA position", "C8"),
                                   ("votes", scenario.num_gts, "GT", "C1")):
        arr = getattr(plan, key)
        bad = np.argwhere((arr < 0) | (arr >= limit))
        if bad.size:
            i, uav = (int(v) for v in bad[0])
            raise PlanError(source, f"{key}[{i}][{uav}]", f"slot {i + 1}, UAV {uav}: {what} {int(arr[i, uav])} "
                            f"outside 0..{limit - 1} ({code}; {len(bad)} such entries)")
    if not (plan.slot_s > 0).all():     # NaN-safe: a NaN duration is not positive either
        i = int(np.argwhere(~(plan.slot_s > 0))[0][0])
        raise PlanError(source, f"slot_s[{i}]", f"slot {i + 1} lasts {plan.slot_s[i]} s; durations must be positive")
    start_cells = np.asarray(scenario.uavs.start_cells)
    start_levels = np.asarray(scenario.uavs.start_levels)
    for key, got, want in (("cells", plan.cells[0], start_cells), ("levels", plan.levels[0], start_levels)):
        mismatch = np.argwhere((got != want).reshape(j, -1).any(axis=-1))
        if mismatch.size:
            uav = int(mismatch[0][0])
            raise PlanError(source, f"{key}[0][{uav}]", f"UAV {uav} starts at {got[uav].tolist()} but the scenario "
                            f"starts it at {want[uav].tolist()}")


def load_plan(path: str | Path) -> Plan:
    """Read a plan from ``.json`` or ``.npz`` (loaded with ``allow_pickle=False``)."""
    path = Path(path)
    source = str(path)
    check_regular_file(path, PlanError)
    if path.suffix == ".npz":
        return plan_from_dict(_read_npz(path, source), source)
    return plan_from_dict(read_json(path, PlanError), source)


_NPZ_HEADERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def _check_npz_members(path: Path, source: str) -> None:
    """Every member of the archive must be a .npy array whose header declares at most ``MAX_FILE_BYTES``, checked
    from the headers alone before anything is allocated (a member may claim 10^12 floats)."""
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                key = info.filename.removesuffix(".npy")
                if info.file_size > MAX_FILE_BYTES:
                    raise PlanError(source, key, f"holds {info.file_size:,} bytes uncompressed; at most "
                                    f"{MAX_FILE_BYTES:,} are read")
                with archive.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    if version not in _NPZ_HEADERS:
                        raise PlanError(source, key, f"unsupported .npy format version {version}")
                    shape, _, dtype = _NPZ_HEADERS[version](member)
                nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
                if not dtype.hasobject and nbytes > info.file_size:   # object arrays: np.load refuses the pickle
                    raise PlanError(source, key, f"declares shape {shape} ({nbytes:,} bytes) but holds "
                                    f"{info.file_size:,} bytes")
    except PlanError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
        raise PlanError(source, "<npz>", f"not a readable .npz: {err}") from None


def _read_npz(path: Path, source: str) -> dict[str, Any]:
    with open(path, "rb") as fh:
        if fh.read(4) != b"PK\x03\x04":
            raise PlanError(source, "<npz>", "not a .npz file (no zip header)")
    _check_npz_members(path, source)
    try:
        with np.load(path, allow_pickle=False) as npz:
            doc: dict[str, Any] = {key: npz[key] for key in npz.files}
    except ValueError as err:
        if "pickle" in str(err).lower():
            raise PlanError(source, "<npz>", "holds pickled objects, which are refused (allow_pickle=False)") from None
        raise PlanError(source, "<npz>", f"not a readable .npz: {err}") from None
    except (OSError, EOFError) as err:
        raise PlanError(source, "<npz>", f"not a readable .npz: {err}") from None
    for key in ("format", "solver", "meta"):
        if key in doc:
            value = doc[key]
            if value.ndim != 0 or value.dtype.kind != "U":
                raise PlanError(source, key, "must be a 0-d string array in a .npz")
            doc[key] = str(value)
    if "meta" in doc:
        doc["meta"] = parse_json(doc["meta"], f"{source} (meta)", PlanError)
    return doc


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write a plan as ``.json`` or ``.npz`` (by suffix), atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        if path.suffix == ".npz":
            extra: dict[str, Any] = {"format": np.array(PLAN_FORMAT)}
            if plan.solver is not None:
                extra["solver"] = np.array(plan.solver)
            if plan.meta is not None:
                extra["meta"] = np.array(json.dumps(plan.meta))
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **{key: getattr(plan, key) for key in ARRAY_KEYS}, **extra)
        else:
            tmp.write_text(json.dumps(plan.to_json_dict()) + "\n", encoding="utf-8")
        tmp.replace(path)
    except OSError as err:      # name the file the user asked for, not the temporary one
        raise PlanError(str(path), "<file>", f"cannot be written ({err.strerror or err})") from None
