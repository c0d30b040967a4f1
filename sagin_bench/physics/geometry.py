"""Small geometric helpers shared by the physics modules."""

from __future__ import annotations

import torch


def norm(vectors: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis of ``[..., D]`` (D = 2 or 3 in practice), ``[...]``.

    Written as the square root of a sum over the unbound components: for D this small it is several
    times faster than a reduction over the last axis, and it is the same number.
    """
    total = None
    for component in vectors.unbind(-1):
        total = component * component if total is None else total + component * component
    assert total is not None, "norm of zero-length vectors"
    return total.sqrt()
