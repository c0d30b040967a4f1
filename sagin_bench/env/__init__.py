"""The networked-MDP environment: a batched torch core and the PettingZoo ParallelEnv ``sagin_v0`` over it.

``BatchedEnv`` steps B copies of one scenario instance at once (training, benchmarks);
``parallel_env`` wraps it with B = 1 in the PettingZoo Parallel API (outside MARL libraries).
``graph`` holds M21 and ``returns`` M23 and M24; ``actions`` the action formats (dict, box, multidiscrete),
``spaces`` the observation bounds, ``infos`` the numeric per-agent infos. ``torchrl_env`` (TorchRL ``EnvBase``
over ``BatchedEnv``) and ``benchmarl_task`` (a BenchMARL task) need the ``rl`` extra and are imported on their own.
"""

from .core import ActionError, Actions, BatchedEnv, EnvOptions, EpisodeOverError, StepResult
from .graph import adjacency, hop_distances
from .parallel import SaginParallelEnv, parallel_env
from .returns import spatial_weights, spatially_discounted_rewards, spatiotemporal_returns

__all__ = ["ActionError", "Actions", "BatchedEnv", "EnvOptions", "EpisodeOverError", "SaginParallelEnv",
           "StepResult", "adjacency", "hop_distances", "parallel_env", "spatial_weights",
           "spatially_discounted_rewards", "spatiotemporal_returns"]
