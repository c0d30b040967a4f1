"""The SCA stage the oracles share (``ScaStage``) and its cache, stored in a format that cannot run code.

A stage is kept by instance, budget and code version: in memory, and under the run's work folder
(``$SAGIN_BENCH_WORK_DIR/sca_stage/``, which the runner sets) as one ``.npz`` file per key. The file holds the
stage's arrays and a JSON document (``stage.json``: ``STAGE_FORMAT``, the code hash, the key, the dataclass tree),
read with ``allow_pickle=False`` and rebuilt only from the dataclasses in ``_TYPES``: a file anyone could write there
is data, never code. A damaged entry is named in a one-line warning on stderr, deleted and recomputed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import hashlib
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario
from sagin_bench.solver import WORK_DIR_ENV

from .relaxation import ContinuousPlan, RelaxedScore
from .schedule import Played


@dataclass(frozen=True)
class Candidate:
    """One rounded, scheduled and played plan, with the continuous point it came from."""

    label: str
    """Which start and optimiser, e.g. ``patrol/sca``."""
    played: Played
    relaxed: RelaxedScore
    """The relaxation's exact score at the continuous point."""
    point: ContinuousPlan
    status: str
    """The optimiser's and the schedule step's statuses."""
    iterations: int
    elapsed_s: float = 0.0
    """Seconds from the start of the SCA stage that led to it (in whichever job computed the stage) to this
    candidate's plan being played: with the job's setup time, a point of the anytime curve (``anytime_trace``)."""


@dataclass(frozen=True)
class ScaStage:
    """What ``sca_oracle`` computes and ``nlp_oracle`` starts from: every candidate so far and the best SCA one."""

    candidates: tuple[Candidate, ...]
    best: Candidate
    seconds: float
    """Wall time the stage took to compute (in whichever job computed it), s."""


CACHE_SUBDIR = "sca_stage"
"""The SCA stages' folder under the run's work folder (``sagin_bench.solver.WORK_DIR_ENV``)."""
STAGE_FORMAT = "sagin-sca-stage/1"
"""The schema of a stored stage's ``stage.json``."""
_TYPES: dict[str, type] = {cls.__name__: cls for cls in (ScaStage, Candidate, Played, Plan, ContinuousPlan,
                                                          RelaxedScore)}
"""The only classes a stored stage may rebuild."""
_DOCUMENT = "stage.json"


def code_version() -> str:
    """A hash of every source file the SCA stage runs (``sagin_bench`` and ``solvers``, the oracles' budgets
    included): a cached stage is reused only by the same code."""
    digest = hashlib.sha256()
    for package in (Path(__file__).parent, Path(__file__).parents[1] / "sagin_bench"):
        for source in sorted(package.rglob("*.py")):
            digest.update(str(source.relative_to(package.parent)).encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


class DamagedStage(ValueError):
    """A stored stage that is not one this module wrote (or was cut short)."""


def _encode(value: Any, arrays: list[np.ndarray]) -> Any:
    """``value`` as JSON, its arrays and numpy scalars appended to ``arrays`` (referred to by index), floats as
    ``float.hex`` (exact, NaN and infinities included)."""
    if dataclasses.is_dataclass(value) and type(value).__name__ in _TYPES:
        return {"type": type(value).__name__,
                "fields": {f.name: _encode(getattr(value, f.name), arrays) for f in dataclasses.fields(value)}}
    if isinstance(value, (np.ndarray, np.generic)):
        arrays.append(np.asarray(value))
        return {"array" if isinstance(value, np.ndarray) else "scalar": len(arrays) - 1}
    if isinstance(value, float):
        return {"float": value.hex()}
    if isinstance(value, (tuple, list)):
        return {type(value).__name__: [_encode(v, arrays) for v in value]}
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"dict": {k: _encode(v, arrays) for k, v in value.items()}}
    if value is None or isinstance(value, (bool, int, str)):
        return value
    raise TypeError(f"an SCA stage cannot store a {type(value).__name__}")


def _decode(doc: Any, arrays: Any) -> Any:
    """The value ``_encode`` wrote as ``doc`` (``arrays``: the npz file's members); ``DamagedStage`` otherwise."""
    if doc is None or isinstance(doc, (bool, int, str)):
        return doc
    if not (isinstance(doc, dict) and len(doc) in (1, 2)):
        raise DamagedStage(f"unexpected {type(doc).__name__} in the stage document")
    if "type" in doc:
        cls = _TYPES.get(doc["type"])
        fields = doc.get("fields")
        if cls is None or not isinstance(fields, dict) or set(fields) != {f.name for f in dataclasses.fields(cls)}:
            raise DamagedStage(f"{doc['type']!r} is not a stage class with these fields")
        return cls(**{name: _decode(v, arrays) for name, v in fields.items()})
    (kind, body), = doc.items()
    if kind in ("array", "scalar") and isinstance(body, int) and not isinstance(body, bool):
        array = arrays[f"a{body}"]
        return array if kind == "array" else array[()]
    if kind == "float" and isinstance(body, str):
        return float.fromhex(body)
    if kind in ("tuple", "list") and isinstance(body, list):
        items = [_decode(v, arrays) for v in body]
        return tuple(items) if kind == "tuple" else items
    if kind == "dict" and isinstance(body, dict):
        return {k: _decode(v, arrays) for k, v in body.items()}
    raise DamagedStage(f"unknown entry {kind!r} in the stage document")


def write_stage(path: Path, stage: ScaStage, version: str, key: str) -> None:
    """Store ``stage`` at ``path`` (``.npz``), atomically: a temporary file beside it, then a rename."""
    arrays: list[np.ndarray] = []
    doc = {"format": STAGE_FORMAT, "code_version": version, "key": key, "stage": _encode(stage, arrays)}
    members = {f"a{i}": a for i, a in enumerate(arrays)}
    members[_DOCUMENT] = np.frombuffer(json.dumps(doc, separators=(",", ":")).encode(), dtype=np.uint8)
    with tempfile.NamedTemporaryFile("wb", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp",
                                     delete=False) as handle:
        try:
            np.savez(handle, **members)
        except BaseException:
            os.unlink(handle.name)
            raise
    os.replace(handle.name, path)


def read_stage(path: Path, version: str, key: str) -> ScaStage:
    """The stage stored at ``path`` by ``write_stage`` with this ``version`` and ``key``; ``DamagedStage`` (or an
    ``OSError``) for anything else. Nothing in the file is unpickled."""
    try:
        with np.load(path, allow_pickle=False) as members:
            doc = json.loads(members[_DOCUMENT].tobytes().decode())
            if not (isinstance(doc, dict) and doc.get("format") == STAGE_FORMAT):
                raise DamagedStage(f"not a {STAGE_FORMAT} document")
            if doc.get("code_version") != version or doc.get("key") != key:
                raise DamagedStage("written by other code or for another key than its name says")
            stage = _decode(doc.get("stage"), {n: members[n] for n in members.files if n != _DOCUMENT})
    except DamagedStage:
        raise
    except (KeyError, ValueError, EOFError, zipfile.BadZipFile, TypeError, AttributeError, RecursionError) as err:
        first = (str(err).strip().splitlines() or [""])[0][:100]
        raise DamagedStage(f"{type(err).__name__}: {first}" if first else type(err).__name__) from None
    if not isinstance(stage, ScaStage):
        raise DamagedStage("its document is not a ScaStage")
    return stage


class ScaStageCache:
    """The SCA stage by (instance, budget, code version): in memory, and in the run's work folder if set (one
    ``.npz`` per key, ``write_stage``; ``claim`` holds the key's lock file while a process looks the stage up and
    computes it). A stage the wall-time safety net stopped is not kept (it depends on the clock)."""

    def __init__(self) -> None:
        self._memory: dict[str, ScaStage] = {}
        self._version = code_version()

    def key(self, scenario: Scenario, budget: str) -> str:
        """The stage's key: a hash of the scenario, the budget's name and the code version (which covers the
        oracles' budget table)."""
        text = f"{scenario.model_dump_json()}|{budget}|{self._version}"
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _path(self, key: str) -> Path | None:
        folder = os.environ.get(WORK_DIR_ENV)
        return Path(folder) / CACHE_SUBDIR / f"sca_stage_{key}.npz" if folder else None

    @contextlib.contextmanager
    def claim(self, scenario: Scenario, budget: str) -> Iterator[None]:
        """Hold the key's lock (``fcntl.flock`` on ``KEY.lock`` beside the stage; released when the holder exits or
        dies): a second process that needs the same stage blocks here until the first has stored it."""
        path = self._path(self.key(scenario, budget))
        if path is None:
            yield
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.with_suffix(".lock").open("a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def load(self, scenario: Scenario, budget: str) -> ScaStage | None:
        """The stored stage, or None; a damaged file is named on stderr, deleted, and None is returned (the caller
        recomputes and stores the stage)."""
        key = self.key(scenario, budget)
        if key in self._memory:
            return self._memory[key]
        path = self._path(key)
        if path is None or not os.path.lexists(path):
            return None
        try:
            stage = read_stage(path, self._version, key)
        except (DamagedStage, OSError) as err:
            print(f"warning: {path}: damaged SCA stage cache entry ({err}); deleted, computing the stage again",
                  file=sys.stderr)
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        self._memory[key] = stage
        return stage

    def store(self, scenario: Scenario, budget: str, stage: ScaStage) -> None:
        """Keep ``stage`` (in memory and, with a work folder, on disk), unless the safety net stopped it."""
        if any("time" in c.status.lower() for c in stage.candidates):
            return
        key = self.key(scenario, budget)
        self._memory[key] = stage
        path = self._path(key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        write_stage(path, stage, self._version, key)


@functools.cache
def sca_stage_cache() -> ScaStageCache:
    """This process's ``ScaStageCache``."""
    return ScaStageCache()
