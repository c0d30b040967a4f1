"""Training throughput of the six MARL methods: UAV-steps/s of collection plus update, environment included.

For each method, RIS mode and batch size B it builds the trainer (``agents.train.Trainer`` with its default
recipe: H = 64, rollouts of ``--rollout`` slots, PopArt, the C2 multipliers' shaping) on ``paper`` instance 0,
runs one warm-up update, then times ``--updates`` updates, ``--repeats`` times, and reports the median
UAV-steps/s (slots x copies x J per second) and env-steps/s with min and max, the minutes per 1M env-steps,
``uptime``'s load average, and where the time went: environment steps, the collection's forward passes and
sampling, the update's recomputation (forward), backward and optimiser. The greedy evaluation and the logs are
not timed.

    python benchmarks/train_throughput.py --json [--methods neurcomm,...] [--modes gradient,aligned,full]
        [--sizes 16,64,256] [--threads 1] [--device cuda] [--recipes default,quick,size_free]

``--recipes``: ``default`` is ``TrainConfig()``'s recipe; ``quick`` the committed family policies' (``agents.solver.
QUICK``: H = 32, alpha = 0, paced multipliers) and ``size_free`` the same with the size-free GT-token policy
(``--size-free 1``); each run reports env-steps/s (slots x copies per second) beside UAV-steps/s, and env-steps
per CPU second of the process (``time.process_time``: the figure to compare on a loaded machine, with one thread).

Goals (2-core CPU): 1M env-steps (10M UAV-steps) of neurcomm in <= 3 min in aligned mode (issue 11, about 56k
UAV-steps/s), <= 5 min in gradient mode (issue 5) and <= 10 min in full mode (about 17k).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time

import torch

from agents.a2c import a2c_update
from agents.methods import METHODS
from agents.solver import QUICK
from agents.train import TrainConfig, Trainer
from sagin_bench.bench_args import names, positive_int, positive_ints
from sagin_bench.env.limits import check_device
from sagin_bench.errors import ArgumentParser, cli_entry
from sagin_bench.scenario import Scenario, load_scenario

PROG = "python benchmarks/train_throughput.py"
GOALS_UAV_STEPS_PER_S = {"gradient": 10e6 / 300, "aligned": 10e6 / 180, "full": 10e6 / 600}
PHASES = ("env", "collect_forward", "forward", "backward", "optimiser")
RECIPES = {"default": TrainConfig(), "quick": dataclasses.replace(QUICK, train_instances="fixed"),
           "size_free": dataclasses.replace(QUICK, train_instances="fixed", size_free=1)}
"""The recipes timed (on one instance: building fresh instances is not the trainer's work)."""


def time_once(sc: Scenario, method: str, mode: str, b: int, updates: int, device: str,
              rollout: int, recipe: str = "default") -> dict[str, float]:
    """UAV-steps/s of ``updates`` timed updates (after one warm-up) and the seconds spent in each phase."""
    cfg = dataclasses.replace(RECIPES[recipe], method=method, ris_mode=mode, num_envs=b, rollout=rollout,
                              device=device, seed=0, threads=0)
    trainer = Trainer(cfg, None, sc)
    collector, weights = trainer.collector, cfg.loss_weights()
    a2c_update(trainer.policy, trainer.optim, collector.collect(rollout), weights)                  # warm-up
    timings = dict.fromkeys(PHASES, 0.0)
    env = trainer.env
    step = env.step

    def timed_step(actions):  # type: ignore[no-untyped-def]
        begin = time.perf_counter()
        result = step(actions)
        timings["env"] += time.perf_counter() - begin
        return result

    env.step = timed_step  # type: ignore[method-assign]
    start, cpu_start = time.perf_counter(), time.process_time()
    for _ in range(updates):
        begin = time.perf_counter()
        batch = collector.collect(rollout)
        timings["collect_forward"] += time.perf_counter() - begin
        a2c_update(trainer.policy, trainer.optim, batch, weights, timings)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    timings["collect_forward"] -= timings["env"]
    return {"uav_steps_per_s": updates * rollout * b * sc.num_uavs / elapsed,
            "env_steps_per_s": updates * rollout * b / elapsed, "seconds": elapsed,
            "env_steps_per_cpu_s": updates * rollout * b / cpu, "cpu_seconds": cpu,
            **{f"share_{k}": v / elapsed for k, v in timings.items()}}


def time_median(sc: Scenario, method: str, mode: str, b: int, updates: int, device: str,
                repeats: int, rollout: int, recipe: str = "default") -> dict[str, object]:
    """``time_once`` ``repeats`` times: the median run, with the min and max rates."""
    runs = sorted((time_once(sc, method, mode, b, updates, device, rollout, recipe) for _ in range(repeats)),
                  key=lambda r: r["uav_steps_per_s"])
    median = runs[len(runs) // 2]
    minutes = 10e6 / median["uav_steps_per_s"] / 60
    return {"recipe": recipe, "method": method, "mode": mode, "B": b, **median,
            "uav_steps_per_s_min": runs[0]["uav_steps_per_s"],
            "uav_steps_per_s_max": runs[-1]["uav_steps_per_s"], "repeats": repeats,
            "minutes_per_10M_uav_steps": minutes, "minutes_per_1M_env_steps": 1e6 * sc.num_uavs
            / median["uav_steps_per_s"] / 60,
            "goal_met": median["uav_steps_per_s"] >= GOALS_UAV_STEPS_PER_S[mode]}


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--modes", default="aligned,gradient,full")
    parser.add_argument("--sizes", type=positive_ints, default="16,64,256", help="comma-separated batch sizes B")
    parser.add_argument("--rollout", type=positive_int, default=TrainConfig.rollout, help="slots per update")
    parser.add_argument("--updates", type=positive_int, default=18, help="timed updates per run")
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="runs per configuration (the median is reported)")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--recipes", default="default", help=f"comma-separated, of {', '.join(RECIPES)}")
    parser.add_argument("--scenario", default="paper", help="family whose instance 0 is trained on")
    args = parser.parse_args(argv)
    check_device(args.device, PROG, "--device")
    methods = names(args.methods, list(METHODS), PROG, "--methods")
    modes = names(args.modes, list(GOALS_UAV_STEPS_PER_S), PROG, "--modes")
    recipes = names(args.recipes, list(RECIPES), PROG, "--recipes")
    torch.set_num_threads(args.threads)
    sc = load_scenario(args.scenario, 0)
    load_before = os.getloadavg()
    runs = [time_median(sc, method, mode, b, args.updates, args.device, args.repeats, args.rollout, recipe)
            for recipe in recipes for method in methods for mode in modes for b in args.sizes]
    result = {"benchmark": "train_throughput", "scenario": args.scenario,
              "hidden": {r: RECIPES[r].hidden for r in recipes}, "rollout": args.rollout,
              "load_average_1_5_15": {"before": load_before, "after": os.getloadavg()},
              "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
                          "python": platform.python_version(), "device": args.device,
                          "gpu": torch.cuda.get_device_name() if args.device.startswith("cuda") else None},
              "goals_uav_steps_per_s": GOALS_UAV_STEPS_PER_S, "runs": runs}
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
