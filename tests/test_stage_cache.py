"""The SCA stage cache (issue 38): stored as npz + JSON, rebuilt bit for bit, never unpickled; a damaged entry is
named, deleted and recomputed."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from sagin_bench.solver import WORK_DIR_ENV, load_solver
from solvers.stage_cache import (
    CACHE_SUBDIR,
    DamagedStage,
    ScaStage,
    read_stage,
    sca_stage_cache,
    write_stage,
)

from .conftest import tiny_scenario


def _scenario():
    return tiny_scenario(slots=6, gts={"positions_m": [[20.0, 10.0], [60.0, 70.0]], "demand_bits": [6e7, 5e7]})


@pytest.fixture(scope="module")
def stage() -> ScaStage:
    """A real stage: ``sca_oracle`` at the smoke budget on a tiny instance, from the in-memory cache."""
    sca_stage_cache.cache_clear()
    sc = _scenario()
    load_solver("sca_oracle").solve(sc, 0, "smoke")
    found = sca_stage_cache().load(sc, "smoke")
    sca_stage_cache.cache_clear()
    assert found is not None
    return found


def _assert_identical(a: object, b: object, where: str = "stage") -> None:
    """The same tree: same types, arrays of the same dtype, shape and bytes, floats with the same bits."""
    assert type(a) is type(b), where
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_identical(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_identical(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_identical(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (float, np.floating)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), where
    else:
        assert a == b, where


def test_a_stage_round_trips_bit_for_bit(stage, tmp_path) -> None:
    path = tmp_path / "s.npz"
    write_stage(path, stage, "v1", "k1")
    again = read_stage(path, "v1", "k1")
    _assert_identical(stage, again)
    assert again.seconds == stage.seconds and len(again.candidates) == len(stage.candidates) > 0
    for name, value in (("nan", float("nan")), ("inf", float("inf"))):      # the values JSON cannot spell
        odd = dataclasses.replace(stage, seconds=value)
        write_stage(path, odd, "v1", "k1")
        _assert_identical(odd, read_stage(path, "v1", "k1"), name)
    with pytest.raises(DamagedStage, match="other code"):
        read_stage(path, "v2", "k1")


class _Payload:
    def __reduce__(self):
        return (exec, ("open(__import__('os').environ['MARKER'], 'w').close()",))


@pytest.mark.parametrize("content", ["pickle", "garbage", "empty", "npz_without_document"])
def test_a_damaged_or_hostile_entry_is_named_deleted_and_recomputed(content, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(WORK_DIR_ENV, str(tmp_path))
    marker = tmp_path / "ran"
    monkeypatch.setenv("MARKER", str(marker))
    sca_stage_cache.cache_clear()
    sc = _scenario()
    cache = sca_stage_cache()
    path = tmp_path / CACHE_SUBDIR / f"sca_stage_{cache.key(sc, 'smoke')}.npz"
    path.parent.mkdir(parents=True)
    if content == "pickle":
        path.write_bytes(pickle.dumps(_Payload()))
    elif content == "garbage":
        path.write_bytes(b"\x8a\x13 not a stage \x00\xff")
    elif content == "empty":
        path.write_bytes(b"")
    else:
        np.savez(path, a0=np.zeros(3))
    result = load_solver("sca_oracle").solve(sc, 0, "smoke")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: {path}: damaged SCA stage cache entry"), err
    assert not marker.exists()                                            # nothing in the file ran
    assert result.info.extra["sca_stage_cached"] == 0
    sca_stage_cache.cache_clear()                                         # the recomputed stage was stored
    assert isinstance(read_stage(path, sca_stage_cache()._version, sca_stage_cache().key(sc, "smoke")), ScaStage)
    sca_stage_cache.cache_clear()
