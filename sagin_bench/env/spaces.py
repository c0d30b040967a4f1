"""Observation bounds of the environment (the action formats are in ``sagin_bench.env.actions``)."""

from __future__ import annotations

import numpy as np

from .core import LOCAL_OBS, BatchedEnv


def observation_bounds(env: BatchedEnv) -> tuple[np.ndarray, np.ndarray]:
    """``[D]`` float32 lower and upper bounds that every observation of ``env`` lies within (tight).

    The local part and the remaining-demand fractions lie in [0, 1]. GT k's offset from a UAV at x in
    [0, (n_x - 1) cell] is (g_k - x) / area, so it lies in [(g_k - area) / area, g_k / area] (the same along y);
    both bounds are widened by one float32 ulp for the float32 rounding of the observation.
    """
    low = np.zeros(env.obs_dim, dtype=np.float64)
    high = np.ones(env.obs_dim, dtype=np.float64)
    if env.options.observation == "extended":
        k = env.scenario.num_gts
        gt = np.asarray(env.scenario.gts.positions_m, dtype=np.float64)[:, :2]          # [K, 2]
        g = env.scenario.grid
        area = np.array([max(g.nx - 1, 1), max(g.ny - 1, 1)], dtype=np.float64) * g.cell_m
        reach = np.array([g.nx - 1, g.ny - 1], dtype=np.float64) * g.cell_m              # farthest UAV centre
        low[LOCAL_OBS:LOCAL_OBS + 2 * k] = ((gt - reach) / area).reshape(-1)
        high[LOCAL_OBS:LOCAL_OBS + 2 * k] = (gt / area).reshape(-1)
    low32, high32 = low.astype(np.float32), high.astype(np.float32)
    return np.nextafter(low32, np.float32(-np.inf)), np.nextafter(high32, np.float32(np.inf))
