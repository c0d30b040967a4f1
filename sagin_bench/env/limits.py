"""Argument checks shared by the environments' public constructors, and the memory a batch of copies needs.

``parallel_env``, ``SaginTorchRLEnv`` and ``SaginTask`` refuse a bad argument with the one-line ``InputError`` the
command lines print (source: the constructor; key: the argument), and a batch whose estimated memory exceeds the
machine's, with the estimate in the message, before anything is allocated.
"""

from __future__ import annotations

import math
import os

import torch

from ..errors import InputError
from ..scenario import Scenario

MAX_NUM_ENVS = 65_536
"""Most copies one batched environment may step (``agents.train --num-envs`` has the same bound)."""
MAX_NUMBER = 1.7976931348623157e308
"""Largest magnitude a number argument may have (float64's: a larger integer is no float)."""
MAX_ACTION_BINS = 4096
"""Most values per continuous entry of the ``multidiscrete`` action format."""


def check_integer(value: object, source: str, key: str, low: int, high: int) -> int:
    """``value`` must be an ``int`` (not a bool) in ``[low, high]``; else an ``InputError`` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(source, key, f"must be an integer (got {value!r:.40})")
    if not low <= value <= high:
        raise InputError(source, key, f"must be in [{low}, {high}] (got {str(value)[:40]})")
    return value


def check_number(value: object, source: str, key: str, low: float = 0.0) -> float:
    """``value`` must be a finite real number (not a bool) ``>= low``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value if isinstance(value, float) else 0.0) or abs(value) > MAX_NUMBER:
        raise InputError(source, key, f"must be a finite number (got {value!r:.40})")
    if value < low:
        raise InputError(source, key, f"must be >= {low:g} (got {value})")
    return float(value)


def check_device(device: object, source: str, key: str = "device") -> torch.device:
    """``device`` must name a torch device this process has (cpu, or cuda[:i] with CUDA present); ``key`` names the
    argument or flag in the one-line error."""
    try:
        dev = torch.device(device)  # type: ignore[arg-type]
    except (RuntimeError, TypeError, ValueError):
        raise InputError(source, key, f"{device!r:.40} is not a torch device (cpu, cuda, cuda:1)") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(source, key, f"{device}: this torch has no CUDA device")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise InputError(source, key, f"{device}: only {torch.cuda.device_count()} CUDA devices")
    elif dev.type != "cpu":
        raise InputError(source, key, f"{device}: must be cpu or cuda[:index]")
    return dev


def batch_bytes(scenario: Scenario, num_envs: int, ris_mode: str, observation: str) -> int:
    """Estimated bytes of ``num_envs`` copies of ``scenario`` over one recorded episode (float32 physics).

    Per copy: each slot's channels to the RIS (``[J, M]`` complex, with its temporaries, ~40 B an element), the
    observations (``[J, D]``, D = 3K + 4 when ``extended``, 4K + 4 with
    cells) and GT offsets (``[J, K, 2]``), and an episode of
    ``N`` slots kept by a TorchRL rollout and the plan recorder (observation and next observation, the action and
    the RIS recommendation, ``P`` = M in ``full`` mode). Measured on CPU (peak RSS over the import's, one step,
    B = 256): ``paper`` full 55 kB a copy, ``swarm`` full 280 kB; the estimate is 100 and 350 kB (an upper bound,
    with a full episode's rollout)."""
    j, k, m, n = scenario.num_uavs, scenario.num_gts, scenario.num_ris_elements, scenario.num_slots
    c = scenario.num_cells                      # with cells (M27) each slot links every UAV to every cell's RIS
    d = 4 + ((3 + (c > 1)) * k if observation == "extended" else 0)
    p = {"full": m, "gradient": 2}.get(ris_mode, 0)
    per_step = 40 * j * m * c + 4 * j * (d + 2 * k) * 3
    per_episode = n * j * (12 * d + 8 * (p + 8))
    return num_envs * (per_step + per_episode)


def machine_bytes(device: torch.device) -> int:
    """The memory of ``device``: the GPU's, or this machine's physical memory."""
    if device.type == "cuda":
        return int(torch.cuda.get_device_properties(device).total_memory)
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_batch(scenario: Scenario, num_envs: object, source: str, ris_mode: str, observation: str,
                device: torch.device, key: str = "num_envs") -> int:
    """``num_envs`` in ``[1, MAX_NUM_ENVS]`` whose ``batch_bytes`` fits ``device``'s memory; else an ``InputError``
    with the estimate."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or not 1 <= num_envs <= 2**53:
        return check_integer(num_envs, source, key, 1, MAX_NUM_ENVS)
    b = num_envs
    need, have = batch_bytes(scenario, b, ris_mode, observation), machine_bytes(device)
    if need > have:
        raise InputError(source, key, f"{b} copies of {scenario.family} instance {scenario.instance} need about "
                         f"{need / 2**30:.3g} GiB over an episode (estimate), more than the {have / 2**30:.3g} GiB "
                         f"of this {device.type}; use fewer copies")
    return check_integer(b, source, key, 1, MAX_NUM_ENVS)


def resolve_scenario(scenario: object, instance: object, source: str) -> Scenario:
    """The constructors' ``scenario``/``instance`` pair as a ``Scenario`` (``load_scenario``'s checks and errors)."""
    from ..scenario import load_scenario

    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        raise InputError(source, "scenario", f"must be a family name, a file path or a Scenario (got "
                         f"{type(scenario).__name__})")
    return load_scenario(os.fspath(scenario), instance)  # type: ignore[arg-type]
