"""The defaults every user-facing environment shares: ``parallel_env`` (and ``sagin_bench.sagin_v0``),
``SaginTorchRLEnv`` and the BenchMARL task ``SaginTask``.

They are the options the committed policies are trained in: the ``aligned`` RIS mode and the ``extended``
observation (``agents.solver.QUICK``, ``agents.mappo.MappoConfig``), the ``box`` action format of the MAPPO
policies and of every BenchMARL algorithm, and the first training instance (``sagin_bench.scenario.splits``), so
that an environment built with no arguments never trains on a scored instance. ``BatchedEnv``'s ``EnvOptions``
is the engine's own, explicit configuration and keeps its defaults.
"""

from __future__ import annotations

from ..scenario.splits import TRAINING_FIRST

SCENARIO = "paper"
"""The family an environment built without arguments plays."""
INSTANCE = TRAINING_FIRST
"""Its instance: the first training instance (test 0-19 and validation 100-199 are for scoring and selection)."""
RIS_MODE = "aligned"
"""The RIS co-phased toward each UAV's vote: no phase actions (``EnvOptions.ris_mode``)."""
OBSERVATION = "extended"
"""Own state plus every GT's relative position and remaining-demand fraction (``EnvOptions.observation``)."""
ACTION_FORMAT = "box"
"""One float vector of 4 + 1 + P entries per UAV (``sagin_bench.env.actions``)."""
