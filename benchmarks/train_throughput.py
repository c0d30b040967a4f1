"""Training throughput of the six MARL methods: UAV-steps/s of collection plus update, environment included.

For each method, RIS mode and batch size B it builds the trainer's pieces (``BatchedEnv`` with
``record=False``, the method at H = 64, the A2C update) on ``paper`` instance 0, runs one warm-up update,
then times ``--updates`` updates of |B| = 120 slots each, ``--repeats`` times, and reports the median
UAV-steps/s (slots x copies x J per second) with min and max, and where the time went: environment steps,
the collection's forward passes and sampling, the update's recomputation (forward), backward and optimiser.

    python benchmarks/train_throughput.py --json [--methods neurcomm,...] [--modes gradient,aligned,full]
        [--sizes 16,64,256] [--threads 1] [--device cuda]

Goals (issue 5, 2-core CPU): 1M env-steps (10M UAV-steps) of neurcomm in <= 5 min in gradient or aligned
mode (about 33k UAV-steps/s) and <= 10 min in full mode (about 17k).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from agents.a2c import LossWeights, a2c_update, optimiser
from agents.methods import METHODS
from agents.rollout import Collector, action_space
from sagin_bench.env import BatchedEnv, EnvOptions
from sagin_bench.scenario import Scenario, load_scenario

GOALS_UAV_STEPS_PER_S = {"gradient": 10e6 / 300, "aligned": 10e6 / 300, "full": 10e6 / 600}
PHASES = ("env", "collect_forward", "forward", "backward", "optimiser")


def time_once(sc: Scenario, method: str, mode: str, b: int, updates: int, device: str) -> dict[str, float]:
    """UAV-steps/s of ``updates`` timed updates (after one warm-up) and the seconds spent in each phase."""
    torch.manual_seed(0)
    env = BatchedEnv(sc, b, EnvOptions(ris_mode=mode, record=False, reward_scale=1e-7), device=device)
    policy = METHODS[method](sc.num_uavs, env.obs_dim, action_space(env), 64).to(env.device)
    optim = optimiser(policy, 5e-4, 2.5e-4)
    weights = LossWeights(gamma=0.99, alpha=0.9, entropy_beta=0.005, value_coef=0.5, grad_clip=40.0)
    collector = Collector(env, policy)
    a2c_update(policy, optim, collector.collect(120), weights)                  # warm-up
    timings = dict.fromkeys(PHASES, 0.0)
    step = env.step

    def timed_step(actions):  # type: ignore[no-untyped-def]
        begin = time.perf_counter()
        result = step(actions)
        timings["env"] += time.perf_counter() - begin
        return result

    env.step = timed_step  # type: ignore[method-assign]
    start = time.perf_counter()
    for _ in range(updates):
        begin = time.perf_counter()
        rollout = collector.collect(120)
        timings["collect_forward"] += time.perf_counter() - begin
        a2c_update(policy, optim, rollout, weights, timings)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    timings["collect_forward"] -= timings["env"]
    return {"uav_steps_per_s": updates * 120 * b * sc.num_uavs / elapsed, "seconds": elapsed,
            **{f"share_{k}": v / elapsed for k, v in timings.items()}}


def time_median(sc: Scenario, method: str, mode: str, b: int, updates: int, device: str,
                repeats: int) -> dict[str, object]:
    """``time_once`` ``repeats`` times: the median run, with the min and max rates."""
    runs = sorted((time_once(sc, method, mode, b, updates, device) for _ in range(repeats)),
                  key=lambda r: r["uav_steps_per_s"])
    median = runs[len(runs) // 2]
    minutes = 10e6 / median["uav_steps_per_s"] / 60
    return {"method": method, "mode": mode, "B": b, **median, "uav_steps_per_s_min": runs[0]["uav_steps_per_s"],
            "uav_steps_per_s_max": runs[-1]["uav_steps_per_s"], "repeats": repeats,
            "minutes_per_10M_uav_steps": minutes,
            "goal_met": median["uav_steps_per_s"] >= GOALS_UAV_STEPS_PER_S[mode]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--modes", default="gradient,aligned,full")
    parser.add_argument("--sizes", default="16,64,256", help="comma-separated batch sizes B")
    parser.add_argument("--updates", type=int, default=3, help="timed updates per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per configuration (the median is reported)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    sc = load_scenario("paper", 0)
    runs = [time_median(sc, method, mode, int(b), args.updates, args.device, args.repeats)
            for method in args.methods.split(",") for mode in args.modes.split(",") for b in args.sizes.split(",")]
    result = {"benchmark": "train_throughput", "scenario": "paper", "hidden": 64, "rollout": 120,
              "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
                          "python": platform.python_version(), "device": args.device,
                          "gpu": torch.cuda.get_device_name() if args.device.startswith("cuda") else None},
              "goals_uav_steps_per_s": GOALS_UAV_STEPS_PER_S, "runs": runs}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
