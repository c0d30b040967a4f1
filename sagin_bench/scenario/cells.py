"""Split a one-cell scenario instance into C cells (M25): its GTs clustered by position, one RIS per cluster."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ScenarioError
from .model import Scenario, scenario_from_dict

KMEANS_ROUNDS = 100
"""Most Lloyd iterations of the clustering."""


def cluster_gts(positions_m: np.ndarray, count: int, balanced: bool = False) -> np.ndarray:
    """``[K]`` a cluster in 0..count-1 for each of the ``[K, 2]`` GT positions (metres), none empty.

    Lloyd's k-means from a deterministic farthest-point start (the first GT, then repeatedly the GT farthest
    from every centre chosen so far); a cluster that empties keeps its GT nearest to its old centre. ``balanced``:
    every cluster gets K // count GTs (the first K mod count one more), each round by the assignment of GTs to
    the clusters' places of least total distance (``scipy.optimize.linear_sum_assignment``).
    """
    from scipy.optimize import linear_sum_assignment  # here: reading a family's files needs no scipy

    centres = [positions_m[0]]
    for _ in range(1, count):
        far = np.min([np.hypot(*(positions_m - c).T) for c in centres], axis=0)
        centres.append(positions_m[int(far.argmax())])
    centre = np.array(centres, dtype=np.float64)
    labels = np.zeros(len(positions_m), dtype=np.int64)
    for _ in range(KMEANS_ROUNDS):
        dist = np.hypot(*(positions_m[:, None, :] - centre[None]).transpose(2, 0, 1))       # [K, C]
        if balanced:
            places = np.arange(len(positions_m)) % count                                   # [K] a cluster each
            gts, chosen = linear_sum_assignment(dist[:, places])
            labels[gts] = places[chosen]
        else:
            labels = dist.argmin(axis=1)
        for c in set(range(count)) - set(labels.tolist()):
            labels[int(dist[:, c].argmin())] = c
        moved = np.array([positions_m[labels == c].mean(axis=0) for c in range(count)])
        if np.allclose(moved, centre):
            break
        centre = moved
    return labels


def split_into_cells(scenario: Scenario, count: int, balanced: bool = False,
                     job_size_cap: str = "oracles") -> Scenario:
    """``scenario`` with its GTs in ``count`` cells (``cluster_gts``, ``balanced`` or not), each cell's RIS at its
    GTs' centroid moved to the nearest point half a grid cell off the cell centres (so no UAV can reach it), at the
    scenario's RIS height. Cell 0's RIS becomes ``ris.position_m``. The result is validated like any
    sagin-scenario/1 document (with ``job_size_cap``, ``scenario_from_dict``'s)."""
    source = f"scenario {scenario.family} instance {scenario.instance}"
    if not 1 <= count <= scenario.num_gts:
        raise ScenarioError(source, "cells", f"count must be in 1..{scenario.num_gts} (the GTs), got {count}")
    positions = np.asarray(scenario.gts.positions_m, dtype=np.float64)
    labels = cluster_gts(positions, count, balanced)
    side, height = scenario.grid.cell_m, scenario.ris.position_m[2]
    ris = []
    for c in range(count):
        x, y = positions[labels == c].mean(axis=0)
        ris.append([(math.floor(x / side) + 0.5) * side, (math.floor(y / side) + 0.5) * side, height])
    doc = scenario.to_json_dict()
    doc["ris"]["position_m"] = ris[0]
    doc["cells"] = {"gt_cells": labels.tolist(), "ris_positions_m": ris}
    return scenario_from_dict(doc, source, job_size_cap=job_size_cap)
