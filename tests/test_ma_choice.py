"""The MA choice (``solvers.shared.best_ma``) without the RIS cascade per offset is the choice made with it."""

import numpy as np
import pytest
import torch

from sagin_bench.physics.link import direct_gain
from sagin_bench.physics.ris import Reflection, aligned_slopes_rad
from sagin_bench.scenario import load_scenario
from sagin_bench.system import SystemModel
from solvers.shared import best_ma


def _best_ma_through_the_cascade(model: SystemModel, centres_m: torch.Tensor, served: torch.Tensor) -> torch.Tensor:
    """The earlier implementation: every offset's full served link (co-phased reflection, cascade M13)."""
    q = model.ma_offsets_m.shape[0]
    batch = centres_m.shape[:-1]
    ma = torch.arange(q).view(q, *([1] * len(batch))).expand(q, *batch)
    fleet = model.uav_links(centres_m.unsqueeze(0).expand(q, *centres_m.shape), ma)
    served_q = served.unsqueeze(0).expand(q, *served.shape)
    slopes = aligned_slopes_rad(fleet.g_ur, model.g_rg.select(served_q.unsqueeze(-1)))
    link = model.served_link(fleet, Reflection.from_slopes(slopes), served_q)
    sc = model.scenario
    coherent = (sc.ris.amplitude * sc.num_ris_elements * fleet.g_ur.scale
                * model.g_rg.scale[served_q].unsqueeze(-1)).square()
    gain = direct_gain(link.p_los, link.distance_m, sc.radio.xi) + (1.0 - link.p_los) * coherent
    return gain.argmax(dim=0)


@pytest.mark.parametrize("family", ["dense_gts", "deep_urban", "no_ris"])
def test_best_ma_is_the_choice_through_the_full_cascade(family: str) -> None:
    sc = load_scenario(family, 0)
    model = SystemModel.build(sc)
    rng = np.random.default_rng(0)
    g = sc.grid
    n, j = 40, sc.num_uavs
    cells = torch.as_tensor(np.stack([rng.integers(0, g.nx, (n, j)), rng.integers(0, g.ny, (n, j))], axis=-1))
    levels = torch.as_tensor(rng.integers(g.level_min, g.level_max + 1, (n, j)))
    centres = model.positions_m(cells, levels).unsqueeze(1).expand(n, sc.num_gts, j, 3)
    served = torch.arange(sc.num_gts).expand(n, sc.num_gts)
    torch.testing.assert_close(best_ma(model, centres, served), _best_ma_through_the_cascade(model, centres, served),
                               rtol=0, atol=0)
