"""Checkpoints: atomic writes, safe loading (``weights_only=True``), RNG states, and small policy files.

Two kinds of file, both plain dicts of tensors, numbers and strings (loadable with ``weights_only=True``):

- a training checkpoint (``checkpoint.pt`` in a run folder): everything ``--resume`` needs to continue
  bit for bit (weights, optimiser, counters, RNG states, environment state, the method's carry);
- a policy file (``POLICY_FORMAT``): a method's weights and the sizes it was built for, stored in
  float16 (the committed quick-budget checkpoints, ``agents/checkpoints``), with a provenance JSON beside it
  (``POLICY_FIELDS`` lists its keys; a size-free policy's are in ``agents.tokens``' format).
"""

from __future__ import annotations

import json
import os
import random
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sagin_bench.errors import InputError

from .heads import ActionSpace
from .lagrangian import PACED_MAX
from .methods import METHODS, Method

POLICY_FORMAT = "sagin-marl-policy/2"
"""/2: the slot head is categorical, the critic carries PopArt statistics, votes may be masked (issue 11)."""


class CheckpointError(InputError):
    """A checkpoint that cannot be read or does not fit what it is loaded for."""


COMMITTED_DIR = Path(__file__).resolve().parent / "checkpoints"
"""The committed policies (``make retrain``, ``make mappo-policies``): a trainer writes here only when told to."""
WRITE_COMMITTED = "--write-committed"
"""The trainers' flag that lets them replace files under ``COMMITTED_DIR``."""


def is_committed(path: Path) -> bool:
    """Whether ``path`` (after following symlinks) is ``COMMITTED_DIR`` or lies under it."""
    resolved = path.resolve()
    return resolved == COMMITTED_DIR or COMMITTED_DIR in resolved.parents


def check_output(path: Path, prog: str, flag: str, write_committed: bool, folder: bool = False,
                 siblings: tuple[str, ...] = ()) -> Path:
    """Refuse, before any training, an output a run could not write at its end or must not overwrite.

    ``path`` is a folder (``folder``) or a ``.pt`` file, with the files named ``path.with_suffix(s)`` for ``s`` in
    ``siblings`` beside it; the nearest existing ancestor must be a writable folder, nothing in the way may be a
    folder where a file goes (or the reverse), and nothing may be under ``agents/checkpoints`` without
    ``write_committed``. Returns ``path``; else an ``InputError`` naming ``flag``."""
    if is_committed(path) and not write_committed:
        raise InputError(prog, flag, f"{path} is under the committed agents/checkpoints/: pass {WRITE_COMMITTED} to "
                         "replace committed policies (make retrain and make mappo-policies do), or write elsewhere")
    if folder:
        if path.exists() and not path.is_dir():
            raise InputError(prog, flag, f"{path} exists and is not a folder")
        parent = path
    else:
        if path.suffix != ".pt":
            raise InputError(prog, flag, f"{path}: a policy file's name must end in .pt")
        for target in (path, *(path.with_suffix(s) for s in siblings)):
            if target.is_dir():
                raise InputError(prog, flag, f"{target} is a folder, not a file it can write")
        parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(prog, flag, f"{parent} is not a folder, so {path} cannot be written")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(prog, flag, f"{parent} is not writable, so {path} cannot be written")
    return path


def save_atomic(obj: dict[str, Any], path: Path) -> None:
    """``torch.save`` to ``path.tmp``, then ``os.replace``: a reader never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_text_atomic(text: str, path: Path) -> None:
    """Text twin of ``save_atomic``."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(obj: dict[str, Any], path: Path) -> None:
    """JSON twin of ``save_atomic``."""
    write_text_atomic(json.dumps(obj, indent=2, sort_keys=True) + "\n", path)


def load(path: Path) -> dict[str, Any]:
    """Load a checkpoint or policy file with ``weights_only=True``; unreadable files are a ``CheckpointError``."""
    try:
        with warnings.catch_warnings():     # torch's warnings about a bad file come before the error: one line only
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(str(path), "<file>", "no such file") from None
    except Exception as err:  # noqa: BLE001 - any unpickling failure is a bad file, reported in one line
        raise CheckpointError(str(path), "<file>", f"not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(data, dict):
        raise CheckpointError(str(path), "<file>", "not a checkpoint dictionary")
    return data


LOOSE_KEYS = frozenset({"optimiser.state", "rng.cuda"})
"""Parts of a training checkpoint whose layout a fresh trainer cannot predict (Adam's per-parameter state appears
after the first step; CUDA RNG states exist only where CUDA does): their loaders check them."""


def kind_name(kind: type) -> str:
    """``an integer``, ``a number``, ``a string``, ``a boolean`` or ``a NAME``, for messages."""
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(kind, f"a {kind.__name__}")


def check_like(loaded: object, template: object, source: str, key: str = "") -> None:
    """``loaded`` must have the structure of ``template`` (a fresh trainer's ``state()``): the same keys, tensors of
    the same shape and dtype, numbers, strings and lists where they are. Else a ``CheckpointError`` naming the key.

    A checkpoint that passes ``weights_only`` can still hold anything (no ``policy``, a string for a counter, weights
    of another width): this refuses it before any of it is loaded."""
    where = key or "<root>"
    if key in LOOSE_KEYS:
        return
    if isinstance(template, dict):
        if not isinstance(loaded, dict):
            raise CheckpointError(source, where, f"must be a table (got {type(loaded).__name__})")
        for name in template:
            if name not in loaded and f"{key}.{name}".lstrip(".") not in LOOSE_KEYS:
                raise CheckpointError(source, f"{key}.{name}".lstrip("."), "missing key")
        for name in loaded:
            if name not in template and f"{key}.{name}".lstrip(".") not in LOOSE_KEYS:
                raise CheckpointError(source, f"{key}.{name}".lstrip("."), "unknown key")
        for name, value in template.items():
            if name in loaded:
                check_like(loaded[name], value, source, f"{key}.{name}".lstrip("."))
    elif isinstance(template, torch.Tensor):
        if not isinstance(loaded, torch.Tensor):
            raise CheckpointError(source, where, f"must be a tensor (got {type(loaded).__name__})")
        if loaded.shape != template.shape or loaded.dtype != template.dtype:
            raise CheckpointError(source, where, f"is a {loaded.dtype} tensor of shape {list(loaded.shape)}; this "
                                  f"configuration needs {template.dtype} of shape {list(template.shape)}")
    elif isinstance(template, (list, tuple)):
        if not isinstance(loaded, (list, tuple)) or len(loaded) != len(template):
            raise CheckpointError(source, where, f"must be a list of {len(template)} (got {type(loaded).__name__})")
        for i, (a, b) in enumerate(zip(loaded, template, strict=True)):
            check_like(a, b, source, f"{where}[{i}]")
    elif template is not None:
        want = (int, float) if type(template) is float else type(template)
        if isinstance(loaded, bool) != isinstance(template, bool) or not isinstance(loaded, want):
            raise CheckpointError(source, where, f"must be {kind_name(type(template))} (got {loaded!r:.40})")


def rng_states() -> dict[str, Any]:
    """The torch (and CUDA), numpy and Python RNG states as tensors and lists (safe under ``weights_only``)."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    states = {"torch": torch.get_rng_state(), "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos,
                                                          has_gauss, gauss],
              "python": [version, list(internal), py_gauss]}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    """Restore what ``rng_states`` captured."""
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
    kind, keys, pos, has_gauss, gauss = states["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    version, internal, py_gauss = states["python"]
    random.setstate((version, tuple(internal), py_gauss))


def policy_record(policy: Method, meta: dict[str, Any], half: bool = True) -> dict[str, Any]:
    """A policy file's content: weights (float16 when ``half``), the sizes and options they were built for."""
    state = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu())
             for k, v in policy.state_dict().items()}
    s = policy.space
    return {"format": POLICY_FORMAT, "method": policy.name, "hidden": policy.hidden, "num_uavs": policy.num_uavs,
            "shared": policy.shared,
            "obs_dim": policy.obs_dim, "num_ma": s.num_ma, "num_gts": s.num_gts, "phase_dim": s.phase_dim,
            "slot_min_s": s.slot_min_s, "slot_max_s": s.slot_max_s, "periodic_phases": s.periodic_phases,
            "slot_choices": s.slot_choices, "mask_votes": s.mask_votes, "gt_heads": s.gt_heads,
            "grid_span": list(s.grid_span), "size_free": s.size_free, "dual": list(policy.dual or ()),
            "critic_time": policy.critic_time, "meta": dict(meta), "state": state}


POLICY_FIELDS: dict[str, type] = {"format": str, "method": str, "hidden": int, "num_uavs": int, "shared": bool,
                                   "obs_dim": int, "num_ma": int, "num_gts": int, "phase_dim": int,
                                   "slot_min_s": float, "slot_max_s": float, "periodic_phases": bool,
                                   "slot_choices": int, "mask_votes": bool, "gt_heads": bool, "grid_span": list,
                                   "size_free": bool, "dual": list, "critic_time": bool, "meta": dict,
                                   "state": dict}
"""A policy file's keys and their types (``gt_heads``, ``grid_span``, ``shared``, ``size_free``, ``dual`` and
``critic_time`` may be missing in older files). ``size_free``: the policy reads GT tokens and plays any J and K
(``num_uavs``, ``num_gts``, ``obs_dim`` and ``grid_span`` are then the sizes it was built at); ``dual``: the paced
multipliers' [step, window, init] it plays with (``lagrangian.PacedMultipliers``), empty for none; ``critic_time``:
the critic reads the slot's time (``Method``), false when missing."""
OPTIONAL_POLICY_FIELDS = frozenset({"gt_heads", "grid_span", "shared", "size_free", "dual", "critic_time"})
POLICY_LIMITS = {"hidden": 4096, "num_uavs": 1024, "obs_dim": 300_004, "num_ma": 4096, "num_gts": 100_000,
                 "phase_dim": 2**20, "slot_choices": 4096}
"""Largest sizes a policy file may declare (the scenario maxima; ``hidden`` as ``agents.train``'s)."""


def check_policy_fields(record: dict[str, Any], source: str) -> None:
    """A policy file's keys, types and sizes (``POLICY_FIELDS``, ``POLICY_LIMITS``), before anything is built."""
    if record.get("format") != POLICY_FORMAT or record.get("method") not in METHODS:
        raise CheckpointError(source, "format", f"expected {POLICY_FORMAT} with a known method")
    for key, kind in POLICY_FIELDS.items():
        if key not in record:
            if key in OPTIONAL_POLICY_FIELDS:
                continue
            raise CheckpointError(source, key, "missing key")
        value = record[key]
        want: type | tuple[type, ...] = (int, float) if kind is float else ((list, tuple) if kind is list else kind)
        if (isinstance(value, bool) and kind is not bool) or not isinstance(value, want):
            raise CheckpointError(source, key, f"must be {kind_name(kind)} (got {value!r:.40})")
        if key in POLICY_LIMITS and not 1 <= value <= POLICY_LIMITS[key] and not (key == "phase_dim" and value == 0):
            raise CheckpointError(source, key, f"{value} is outside [1, {POLICY_LIMITS[key]}]")
    unknown = [k for k in record if k not in POLICY_FIELDS]
    if unknown:
        raise CheckpointError(source, str(unknown[0])[:60], "unknown key")
    dual = record.get("dual", [])
    if dual and not (len(dual) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in dual)
                     and dual[0] >= 0 and isinstance(dual[1], int) and dual[1] >= 1 and 0 <= dual[2] <= PACED_MAX):
        raise CheckpointError(source, "dual", f"must be empty or [step >= 0, window >= 1, init in [0, {PACED_MAX:g}]] "
                              f"(got {dual!r:.60})")
    span = record.get("grid_span", (1, 1))
    if len(span) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in span):
        raise CheckpointError(source, "grid_span", f"must be two integers >= 1 (got {span!r:.40})")


def policy_from_record(record: dict[str, Any], source: str) -> Method:
    """Rebuild the method a policy file describes (float32 weights); the file is checked key by key first
    (``check_policy_fields``, then its ``state`` against the built method's with ``check_like``)."""
    check_policy_fields(record, source)
    space = ActionSpace(num_ma=record["num_ma"], num_gts=record["num_gts"], phase_dim=record["phase_dim"],
                        slot_min_s=record["slot_min_s"], slot_max_s=record["slot_max_s"],
                        periodic_phases=record["periodic_phases"], slot_choices=record["slot_choices"],
                        mask_votes=record["mask_votes"], gt_heads=record.get("gt_heads", False),
                        grid_span=tuple(record.get("grid_span", (1, 1))), size_free=record.get("size_free", False))
    dual = record.get("dual", [])
    try:
        policy = METHODS[record["method"]](record["num_uavs"], record["obs_dim"], space, record["hidden"],
                                           shared=bool(record.get("shared", False)),
                                           dual=(float(dual[0]), int(dual[1]), float(dual[2])) if dual else None,
                                           critic_time=record.get("critic_time", False))
    except ValueError as err:
        raise CheckpointError(source, "size_free", str(err)) from None
    stored = {k: v.float() if isinstance(v, torch.Tensor) and v.is_floating_point() else v
              for k, v in record["state"].items()}            # float16 (committed files) or float32
    check_like(stored, policy_record(policy, {}, half=False)["state"], source, "state")
    policy.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in record["state"].items()})
    return policy
