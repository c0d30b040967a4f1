"""C2 as a constraint: Lagrange multipliers on the relative demand shortfall (primal-dual, RCPO style).

Problem P1 asks for the least energy per bit subject to every GT's demand (C2). The A2C methods maximise the M24
return of the M22 rewards; with multipliers lambda_k >= 0 on the constraints g_k = 1 - b_k / D_k <= 0 (b_k the
bits GT k received in the episode, D_k its demand) the Lagrangian of one episode is

    L(pi, lambda) = E_pi[ sum_n sum_j R_j[n] ] - J sum_k lambda_k E_pi[ 1 - min(b_k, D_k) / D_k ].

Capping b_k at D_k changes nothing where the constraint binds and pays nothing for over-serving. Since
min(b_k, D_k) = sum_n (min(b_k[n], D_k) - min(b_k[n-1], D_k)) (b_k[n] the bits received up to slot n), the
penalty splits over slots: the primal step is A2C on the shaped local reward

    R'_j[n] = R_j[n] + sum_k lambda_k (min(b_k[n], D_k) - min(b_k[n-1], D_k)) / D_k,

the same demand term for every UAV (the fleet serves the GT together; its J copies sum to J times the fleet's
term, which is why L carries the factor J). The dual step, after every finished episode, is projected gradient
ascent on the violation. Two forms:

- one multiplier per GT (``shared=False``: a fixed training instance, where GT k is one terminal):

      lambda_k <- clip(lambda_k + eta * mean_copies clip(1 - b_k / D_k, -1, 1), 0, lambda_max),

  raising lambda_k while GT k is short and lowering it while GT k is over-served (its constraint is slack);
- one multiplier for all GTs (``shared=True``: fresh instances every episode, where GT k of one instance is not
  GT k of the next). Its constraint must mean the same on every instance and must not let one GT's surplus pay for
  another's shortfall, so it is the mean relative shortfall s = mean_k max(0, 1 - b_k / D_k) in [0, 1] (a fraction
  of each GT's own demand, whatever the instance's demands are) held at or below a tolerance delta
  (``target``): the penalty lambda * sum_k (1 - min(b_k, D_k) / D_k) = lambda K s is the bonus above with one
  lambda, and the dual step is

      lambda <- clip(lambda + eta * (mean_copies s - delta), 0, lambda_max).

  Over-serving a GT leaves s unchanged (its term is 0); lambda falls only while the fleet meets the demands to
  within delta on average, and rises otherwise.

With fresh instances the demands D_k are the current episode's instance's: ``set_demand`` switches them whenever the
training moves to the next instance, so the bonus and the dual step never read another instance's demands.
"""

from __future__ import annotations

import torch

LAMBDA_MAX = 100.0
"""Upper bound of every multiplier (keeps the shaped rewards bounded while a demand is out of reach)."""


def capped_fraction(bits: torch.Tensor, demand_bits: torch.Tensor) -> torch.Tensor:
    """``[..., K]`` min(b_k, D_k) / D_k of ``bits [..., K]`` and demands ``[K]``; 1 where D_k = 0 (nothing to meet)."""
    d = demand_bits.to(bits.device)
    return torch.where(d > 0, torch.minimum(bits, d) / d.clamp_min(1e-300), torch.ones_like(bits))


def demand_gain(values: torch.Tensor, demand_bits: torch.Tensor, bits_before: torch.Tensor,
                bits_after: torch.Tensor) -> torch.Tensor:
    """``[B, K]`` each GT's term lambda_k (min(b_k[n], D_k) - min(b_k[n-1], D_k)) / D_k of the slot's demand bonus.

    Args:
        values: lambda, ``[K]``, ``[1]`` (shared) or ``[B, K]`` (one per copy).
        demand_bits: ``[K]`` D_k.
        bits_before, bits_after: ``[B, K]`` bits each GT had received before and after the slot (float64).
    """
    gain = capped_fraction(bits_after, demand_bits) - capped_fraction(bits_before, demand_bits)
    return gain * values.to(gain.device)


def demand_bonus(values: torch.Tensor, demand_bits: torch.Tensor, bits_before: torch.Tensor,
                 bits_after: torch.Tensor) -> torch.Tensor:
    """``[B]`` the slot's demand term sum_k lambda_k (min(b_k[n], D_k) - min(b_k[n-1], D_k)) / D_k (arguments as in
    ``demand_gain``)."""
    return demand_gain(values, demand_bits, bits_before, bits_after).sum(dim=-1)


BONUS_CREDITS = ("fleet", "voters")
"""Who is paid the slot's demand term: every UAV alike (``fleet``), or the UAVs that voted for each GT
(``voters``, ``credit_voters``)."""


def credit_voters(gain: torch.Tensor, votes: torch.Tensor) -> torch.Tensor:
    """``[B, J]`` the demand term paid to the voters: UAV j receives J g_v / n_v for its vote v, ``gain [B, K]`` the
    per-GT terms g_k (``demand_gain``), ``votes [B, J]`` the GT each UAV voted for, n_v the UAVs that voted for v.

    A GT is served only if some UAV voted for it (M16, M26), so the J payments sum to J sum_k g_k per copy, the
    fleet's ``fleet`` credit in total; a UAV whose GT was not served is paid nothing for that slot.
    """
    j = votes.shape[-1]
    count = torch.zeros_like(gain).scatter_add_(-1, votes, torch.ones_like(votes, dtype=gain.dtype))
    return gain.gather(-1, votes) * j / count.gather(-1, votes)


class DemandMultipliers:
    """The multipliers lambda (``[K]`` or ``[1]``, float64) and their two uses.

    Args:
        demand_bits: ``[K]`` D_k.
        lr: eta, the dual step per finished episode.
        init: lambda's initial value.
        shared: one multiplier for all GTs, on the mean relative shortfall.
        target: delta, the mean relative shortfall (a fraction in [0, 1)) the shared multiplier tolerates; unused by
            per-GT multipliers.
    """

    def __init__(self, demand_bits: torch.Tensor, lr: float, init: float, shared: bool, target: float = 0.0) -> None:
        if not 0.0 <= target < 1.0:
            raise ValueError(f"DemandMultipliers: target must be in [0, 1) (got {target!r})")
        if not (lr >= 0.0 and 0.0 <= init <= LAMBDA_MAX):
            raise ValueError(f"DemandMultipliers: lr must be >= 0 and init in [0, {LAMBDA_MAX}] (got {lr!r}, {init!r})")
        self.demand = demand_bits.to(torch.float64)
        self.lr, self.shared, self.target = lr, shared, target
        self.values = torch.full((1 if shared else self.demand.numel(),), float(init), dtype=torch.float64)

    def set_demand(self, demand_bits: torch.Tensor) -> None:
        """Switch to another instance's ``[K']`` demands D_k (bits); only a shared multiplier can follow an instance
        whose GTs are not the same terminals (per-GT multipliers name one instance's GTs)."""
        if not self.shared and demand_bits.numel() != self.demand.numel():
            raise ValueError("per-GT multipliers cannot follow an instance with another number of GTs")
        self.demand = demand_bits.to(torch.float64)

    def bonus(self, bits_before: torch.Tensor, bits_after: torch.Tensor) -> torch.Tensor:
        """``[B]`` the slot's demand term (``demand_bonus``) of ``[B, K]`` bits before and after the slot."""
        return demand_bonus(self.values, self.demand, bits_before, bits_after)

    def gain(self, bits_before: torch.Tensor, bits_after: torch.Tensor) -> torch.Tensor:
        """``[B, K]`` the slot's per-GT demand terms (``demand_gain``)."""
        return demand_gain(self.values, self.demand, bits_before, bits_after)

    def violation(self, bits: torch.Tensor) -> torch.Tensor:
        """``[K]`` mean over copies of clip(1 - b_k / D_k, -1, 1) (0 where D_k = 0), ``bits [B, K]`` an episode's."""
        d = self.demand.to(bits.device)
        g = torch.where(d > 0, 1.0 - bits / d.clamp_min(1e-300), torch.zeros_like(bits)).clamp(-1.0, 1.0)
        return g.mean(dim=0).cpu()

    def _shortfalls(self, bits: torch.Tensor) -> torch.Tensor:
        """``[..., K]`` max(0, 1 - b_k / D_k) = 1 - min(b_k, D_k) / D_k (0 where D_k = 0)."""
        return 1.0 - capped_fraction(bits, self.demand)

    def shortfall(self, bits: torch.Tensor) -> torch.Tensor:
        """``[B]`` each copy's mean relative shortfall s = mean_k max(0, 1 - b_k / D_k), ``bits [B, K]``."""
        return self._shortfalls(bits).mean(dim=-1)

    def update(self, bits: torch.Tensor) -> torch.Tensor:
        """The dual step after an episode whose copies delivered ``bits [B, K]``; returns its ``[K]`` violation."""
        g = self.violation(bits)
        step = (self.shortfall(bits).mean() - self.target).reshape(1).cpu() if self.shared else g
        self.values = (self.values + self.lr * step).clamp(0.0, LAMBDA_MAX)
        return g

    def penalty(self, bits: torch.Tensor) -> torch.Tensor:
        """``[B]`` sum_k lambda_k (1 - min(b_k, D_k) / D_k): the episode's Lagrangian penalty per UAV and fleet term."""
        return (self._shortfalls(bits) * self.values.to(bits.device)).sum(dim=-1)


PACED_MAX = 10.0
"""Upper bound of a paced multiplier: its feature log1p(lambda) stays in [0, log 11] and its bonus bounded."""


class PacedMultipliers:
    """Per-GT, per-copy multipliers ``[B, K]`` whose dual dynamics run inside every episode (state-augmented C2).

    The state-augmented Lagrangian (NaderiAlizadeh, Eisen and Ribeiro 2022): the policy takes the multipliers as
    inputs, and the dual dynamics run while it acts, at training and at execution alike. Each GT k holds lambda_k
    (``init`` at the episode's start) and, every ``window`` slots T0 and after the last slot, takes the dual step

        lambda_k <- clip(lambda_k + eta * g_k, 0, PACED_MAX),
        g_k = clip((N / T0) * (p_k - d_k), -1, 1)   while GT k's demand is unmet,   g_k = -1   once it is met,

    with d_k the fraction of D_k GT k received in the window and p_k = r_k * T0 / (N - n0) its pace: the fraction
    r_k still unmet at the window's start n0, spread evenly over the slots left. g_k = 0 on pace, 1 a window's pace
    short, and a met GT's multiplier falls by eta per window to 0 (its bonus term is 0 already: min(b_k, D_k) no
    longer grows). Zero tolerance: a GT behind its pace is pulled whatever the others deliver. Every term is GT k's
    own (its demand and bits), so each GT can run its dual step and broadcast lambda_k with its remaining demand:
    execution stays decentralised, and the dynamics restart from ``init`` on every instance, seen or not.

    The primal reward is ``DemandMultipliers``' bonus with each copy's current lambda_k. ``eta`` = 0.5 and T0 = 5
    slots move lambda_k across [0, PACED_MAX] in 20 windows: within one 100-slot episode, so the multipliers settle
    each episode and need no training budget of their own.

    Args:
        step: eta, the dual step per window.
        window: T0, slots per window.
        init: lambda_k at every episode's start.
    """

    def __init__(self, step: float = 0.5, window: int = 5, init: float = 1.0) -> None:
        if not (step >= 0.0 and window >= 1 and 0.0 <= init <= PACED_MAX):
            raise ValueError(f"PacedMultipliers: need step >= 0, window >= 1 and init in [0, {PACED_MAX}] "
                             f"(got {step!r}, {window!r}, {init!r})")
        self.step, self.window, self.init = step, window, init
        self.demand = torch.zeros(0, dtype=torch.float64)
        self.values = torch.zeros(1, 0, dtype=torch.float64)
        self.num_slots = 1
        self.window_start = torch.zeros(1, 0, dtype=torch.float64)

    def start(self, demand_bits: torch.Tensor, num_envs: int, num_slots: int) -> None:
        """A new episode of an instance with ``[K]`` demands D_k (bits) in ``num_envs`` copies of ``num_slots`` slots:
        every multiplier back to ``init`` (nothing carries over from another instance or episode)."""
        self.demand = demand_bits.to(torch.float64)
        self.num_slots = num_slots
        k = self.demand.numel()
        self.values = torch.full((num_envs, k), float(self.init), dtype=torch.float64, device=self.demand.device)
        self.window_start = torch.zeros(num_envs, k, dtype=torch.float64, device=self.demand.device)

    def bonus(self, bits_before: torch.Tensor, bits_after: torch.Tensor) -> torch.Tensor:
        """``[B]`` the slot's demand term (``demand_bonus``) with each copy's own lambda_k."""
        return demand_bonus(self.values, self.demand, bits_before, bits_after)

    def gain(self, bits_before: torch.Tensor, bits_after: torch.Tensor) -> torch.Tensor:
        """``[B, K]`` the slot's per-GT demand terms (``demand_gain``) with each copy's own lambda_k."""
        return demand_gain(self.values, self.demand, bits_before, bits_after)

    def after_slot(self, slot_index: int, bits: torch.Tensor) -> None:
        """The dual step when slot ``slot_index`` (1-based, slots played so far) closes a window or the episode;
        ``bits [B, K]`` what each GT has received so far."""
        if slot_index % self.window and slot_index < self.num_slots:
            return
        start = slot_index - (slot_index - 1) % self.window - 1          # n0, the window's first slot (0-based)
        got = capped_fraction(bits, self.demand)
        pace = (1.0 - self.window_start) * (slot_index - start) / max(self.num_slots - start, 1)
        g = ((pace - (got - self.window_start)) * self.num_slots / self.window).clamp(-1.0, 1.0)
        g = torch.where(got >= 1.0, torch.full_like(g, -1.0), g)
        self.values = (self.values + self.step * g.to(self.values.device)).clamp(0.0, PACED_MAX)
        self.window_start = got

    def features(self) -> torch.Tensor:
        """``[B, K]`` log1p(lambda_k): what GT k broadcasts to the UAVs (in [0, log(1 + PACED_MAX)])."""
        return torch.log1p(self.values)

    def penalty(self, bits: torch.Tensor) -> torch.Tensor:
        """``[B]`` sum_k lambda_k (1 - min(b_k, D_k) / D_k) at the episode's last multipliers (for the log)."""
        return ((1.0 - capped_fraction(bits, self.demand)) * self.values.to(bits.device)).sum(dim=-1)

    def violation(self, bits: torch.Tensor) -> torch.Tensor:
        """``[K]`` mean over copies of the relative shortfall max(0, 1 - b_k / D_k) of an episode's ``bits [B, K]``."""
        return (1.0 - capped_fraction(bits, self.demand)).mean(dim=0).cpu()
