"""``sagin_v0`` as PettingZoo environments ship (``from pettingzoo.butterfly import pistonball_v6``)::

    from sagin_bench import sagin_v0

    env = sagin_v0.parallel_env()                 # the Parallel API: every UAV acts every slot
    observations, infos = env.reset(seed=0)
    aec = sagin_v0.env()                          # the AEC API (one agent at a time), order enforced

``parallel_env`` is ``SaginParallelEnv`` (``sagin_bench.env.parallel``); ``raw_env`` the same environment in the
AEC API (PettingZoo's ``parallel_to_aec_wrapper``), and ``env`` that with PettingZoo's ``OrderEnforcingWrapper``.
No wrapper clips or repairs actions: the environment itself refuses an action outside its space (``ActionError``).
Every function takes the environment's options as keywords (``scenario``, ``instance``, ``ris_mode``,
``observation``, ``reward``, ``reward_scale``, ``action_format``, ``action_bins``, ``dtype``, ``device``); the
defaults are ``sagin_bench.env.defaults``: a training instance of ``paper``, the ``aligned`` RIS mode, the
``extended`` observation and ``box`` actions, as the committed policies are trained.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .env.parallel import SaginParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**options: Any) -> SaginParallelEnv:
    """The environment in PettingZoo's Parallel API (``SaginParallelEnv(**options)``)."""
    return SaginParallelEnv(**options)


def raw_env(**options: Any) -> AECEnv:
    """The environment in PettingZoo's AEC API, unwrapped: agents act one at a time and the slot is played once the
    last one has acted."""
    return parallel_to_aec_wrapper(parallel_env(**options))


def env(**options: Any) -> AECEnv:
    """``raw_env`` with PettingZoo's ``OrderEnforcingWrapper`` (``step`` before ``reset`` is an error)."""
    return OrderEnforcingWrapper(raw_env(**options))
