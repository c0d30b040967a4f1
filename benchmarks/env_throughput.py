"""Throughput of the batched environment core, against a plain per-UAV Python-loop step.

For each scenario (``paper``, ``dense_gts``), RIS mode (full, gradient, aligned) and batch size B it
steps ``BatchedEnv`` with uniformly random valid actions generated in batch on the device (a pool of
4 batches made before timing, cycled), and reports env-steps/s, UAV-steps/s and the peak resident
memory of the run. The loop reference computes one env-step of the same physics with Python loops
over UAVs and RIS elements (``math`` on floats), checked against the batched step's reward.

The ``torchrl`` rows step ``SaginTorchRLEnv`` (``sagin_bench.env.torchrl_env``, box actions from a pool of
TensorDicts, through TorchRL's public ``step``) beside ``BatchedEnv`` in the same run, alternating the two.

    python benchmarks/env_throughput.py --json [--device cuda] [--sizes 1,64,1024,4096] [--torchrl-sizes 1024]

Goals (issue 3, 2-core CPU, ``paper``, float32, B = 4096): >= 200k env-steps/s in the aligned and
gradient modes, >= 50k in full mode, >= 100x the loop reference. Issue 12: the TorchRL env at B = 1024
>= 80 % of ``BatchedEnv``'s env-steps/s.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import torch

from sagin_bench.bench_args import names, optional_positive_ints, positive_int, positive_ints, positive_seconds
from sagin_bench.env import Actions, BatchedEnv, EnvOptions
from sagin_bench.env.limits import check_device
from sagin_bench.errors import ArgumentParser, cli_entry
from sagin_bench.physics.kinematics import HOR_DELTAS_CELLS, VER_DELTAS_LEVELS
from sagin_bench.scenario import Scenario, family_names, load_scenario

MODES = ("full", "gradient", "aligned")
PROG = "python benchmarks/env_throughput.py"


def random_actions(env: BatchedEnv, gen: torch.Generator) -> Actions:
    """Uniform random valid actions for every copy and UAV, made on the env's device."""
    sc, (b, j), dev = env.scenario, (env.num_envs, env.num_uavs), env.device
    u = sc.uavs

    def ints(high: int) -> torch.Tensor:
        return torch.randint(0, high, (b, j), generator=gen).to(dev)

    return Actions(hor=ints(5), ver=ints(3), ma=ints(sc.num_ma_positions), vote=ints(sc.num_gts),
                   slot=torch.empty(b, j).uniform_(u.slot_min_s, u.slot_max_s, generator=gen).to(dev, env.dtype),
                   phase=torch.empty(b, j, env.phase_dim).uniform_(-math.pi, math.pi, generator=gen).to(dev, env.dtype))


def _reset_peak_rss() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_mib() -> float | None:
    """Peak resident memory since the last reset (Linux VmHWM), MiB; None where /proc is not available."""
    try:
        status = Path("/proc/self/status").read_text()
    except OSError:
        return None
    for line in status.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return None


def time_batched(sc: Scenario, mode: str, b: int, device: str, min_seconds: float, graph: bool = False,
                 repeats: int = 3) -> dict[str, object]:
    """``time_once`` ``repeats`` times: the median rate (the VM's runs vary by tens of percent), with min and max."""
    runs = [time_once(sc, mode, b, device, min_seconds, graph) for _ in range(repeats)]
    rates = sorted(float(r["env_steps_per_s"]) for r in runs)  # type: ignore[arg-type]
    median = rates[len(rates) // 2]
    out = dict(next(r for r in runs if r["env_steps_per_s"] == median))
    out.update(repeats=repeats, env_steps_per_s_min=rates[0], env_steps_per_s_max=rates[-1])
    return out


def time_once(sc: Scenario, mode: str, b: int, device: str, min_seconds: float,
              graph: bool = False) -> dict[str, object]:
    """Env-steps/s of ``BatchedEnv`` (record=False, float32) and the run's peak memory; with ``graph`` every
    step also computes the next slot's adjacency and hop distances: what a trainer needs once per step
    (messages travel on the next slot's graph, and it is the graph M23 pairs with the next slot's rewards)."""
    can_reset = _reset_peak_rss()
    env = BatchedEnv(sc, b, EnvOptions(ris_mode=mode, record=False), device=device)
    gen = torch.Generator().manual_seed(0)
    pool = [random_actions(env, gen) for _ in range(4)]
    for a in pool[:2]:                                       # warm-up
        env.step(a)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    steps, start = 0, time.perf_counter()
    while True:
        result = env.step(pool[steps % 4])
        if graph:
            _ = result.adjacency, result.hops
        steps += 1
        if env.done:
            env.reset()
        if device.startswith("cuda") and steps % 10 == 0:
            torch.cuda.synchronize()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds and steps >= 5:
            break
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        elapsed = time.perf_counter() - start
    rate = steps * b / elapsed
    out: dict[str, object] = {"B": b, "steps_timed": steps, "ms_per_step": 1e3 * elapsed / steps,
                              "env_steps_per_s": rate, "uav_steps_per_s": rate * sc.num_uavs}
    out["peak_rss_mib"] = _peak_rss_mib() if can_reset else None
    if device.startswith("cuda"):
        out["peak_gpu_mib"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def time_torchrl_once(sc: Scenario, mode: str, b: int, device: str, min_seconds: float) -> float:
    """Env-steps/s of ``SaginTorchRLEnv`` through ``EnvBase.step``: box actions, and the options of ``time_once``'s
    ``BatchedEnv`` (local observation, record=False, no graph infos)."""
    from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv

    env = SaginTorchRLEnv(sc, num_envs=b, ris_mode=mode, observation="local", action_format="box", record=False,
                          device=device)
    gen = torch.Generator().manual_seed(0)
    pool = []
    for _ in range(4):
        td = env.reset()
        td.set((GROUP, "action"), env.layout.encode(random_actions(env.core, gen)).to(torch.float32))
        pool.append(td)
    env.reset()
    for td in pool[:2]:                                      # warm-up
        env.step(td)
    steps, start = 0, time.perf_counter()
    while True:
        env.step(pool[steps % 4])
        steps += 1
        if env.core.done:
            env.reset()
        if device.startswith("cuda") and steps % 10 == 0:
            torch.cuda.synchronize()
        if time.perf_counter() - start >= min_seconds and steps >= 5:
            break
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return steps * b / (time.perf_counter() - start)


def time_torchrl_vs_batched(sc: Scenario, mode: str, b: int, device: str, min_seconds: float,
                            repeats: int) -> dict[str, object]:
    """Median env-steps/s of ``SaginTorchRLEnv`` and of ``BatchedEnv``, timed alternately, and their ratio."""
    torchrl_rates, batched_rates = [], []
    for _ in range(repeats):
        batched_rates.append(float(time_once(sc, mode, b, device, min_seconds)["env_steps_per_s"]))  # type: ignore[arg-type]
        torchrl_rates.append(time_torchrl_once(sc, mode, b, device, min_seconds))
    torchrl_rate, batched_rate = sorted(torchrl_rates)[repeats // 2], sorted(batched_rates)[repeats // 2]
    return {"scenario": sc.family, "mode": mode, "B": b, "torchrl_env_steps_per_s": torchrl_rate,
            "batched_env_steps_per_s": batched_rate, "ratio": torchrl_rate / batched_rate,
            "torchrl_env_steps_per_s_all": torchrl_rates, "batched_env_steps_per_s_all": batched_rates,
            "goal_ratio": 0.8, "met": torchrl_rate / batched_rate >= 0.8}


# ---- the reference: one env-step written as plain loops -----------------------------------------

def loop_step(sc: Scenario, cells: list[list[int]], levels: list[int], a: dict[str, list]) -> list[float]:
    """One slot of one environment, UAV by UAV and element by element; returns each UAV's M22 reward (Mbit/J).

    ``a`` holds per-UAV lists: hor, ver, ma, vote, slot, and phases as full M-vectors.
    """
    g, u, radio, ris = sc.grid, sc.uavs, sc.radio, sc.ris
    j_count, m_count = sc.num_uavs, sc.num_ris_elements
    k_wave = 2 * math.pi / radio.wavelength_m
    new_cells, new_levels, step_h, step_v = [], [], [], []
    for j in range(j_count):                                                   # M3
        dx, dy = HOR_DELTAS_CELLS[a["hor"][j]]
        x, y = cells[j][0] + dx, cells[j][1] + dy
        if not (0 <= x < g.nx and 0 <= y < g.ny):
            x, y = cells[j]
        h = levels[j] + VER_DELTAS_LEVELS[a["ver"][j]]
        if not g.level_min <= h <= g.level_max:
            h = levels[j]
        new_cells.append((x, y))
        new_levels.append(h)
        step_h.append(math.hypot(x - cells[j][0], y - cells[j][1]) * g.cell_m)
        step_v.append(abs(h - levels[j]) * g.level_m)
    t = max(sum(a["slot"]) / j_count, max(max(sh / u.vmax_h_mps, sv / u.vmax_v_mps)      # M4
                                           for sh, sv in zip(step_h, step_v, strict=True)))
    r = u.rotor
    energy = []
    for j in range(j_count):                                                   # M5-M7
        v, w = step_h[j] / t, step_v[j] / t
        p = (r.P0_w * (1 + 3 * v * v / r.U_tip_mps ** 2) + 0.5 * r.d0 * r.rho_kg_m3 * r.s * r.G_m2 * v ** 3
             + r.P1_w * math.sqrt(math.sqrt(1 + v ** 4 / (4 * r.v0_mps ** 4)) - v * v / (2 * r.v0_mps ** 2))
             + r.P2_w_per_mps * w)
        energy.append(t * p)
    counts = [0] * sc.num_gts                                                  # M16
    for vote in a["vote"]:
        counts[vote] += 1
    k = counts.index(max(counts))
    gx, gy = sc.gts.positions_m[k]
    rx, ry, rz = ris.position_m

    def response(px: float, py: float, pz: float) -> list[complex]:              # M11
        d = math.sqrt((px - rx) ** 2 + (py - ry) ** 2 + (pz - rz) ** 2)
        ux, uy = (px - rx) / d, (py - ry) / d
        amp = math.sqrt(radio.xi) / d
        out = []
        for m in range(m_count):
            m_r, m_c = divmod(m, ris.cols)
            phase = -k_wave * (m_r * ris.row_spacing_m * ux + m_c * ris.col_spacing_m * uy)
            out.append(amp * complex(math.cos(phase), math.sin(phase)))
        return out

    g_rg = response(gx, gy, 0.0)
    theta = [0j] * m_count                                                     # M12
    for j in range(j_count):
        for m in range(m_count):
            w = a["phases"][j][m]
            theta[m] += complex(math.cos(w), math.sin(w)) / j_count
    gain = 0.0
    for j in range(j_count):                                                   # M8-M14
        ox, oy = sc.antenna.offsets_m[a["ma"][j]]
        px, py, pz = new_cells[j][0] * g.cell_m + ox, new_cells[j][1] * g.cell_m + oy, new_levels[j] * g.level_m
        rho = math.hypot(px - gx, py - gy)
        p_los = 1 / (1 + radio.los_a * math.exp(-radio.los_b * (math.degrees(math.atan2(pz, rho)) - radio.los_a)))
        g_ur = response(px, py, pz)
        h = ris.amplitude * sum(g_rg[m] * theta[m] * g_ur[m] for m in range(m_count))
        gain += p_los * radio.xi / (rho * rho + pz * pz) + (1 - p_los) * abs(h) ** 2
    rate = radio.bandwidth_hz * math.log2(1 + gain * u.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz))
    return [t * rate / e * 1e-6 for e in energy]                                # M22, Mbit/J


def time_loop(sc: Scenario, repeats: int) -> dict[str, object]:
    """Seconds per env-step of the loop reference, and its agreement with the batched step (full mode)."""
    env = BatchedEnv(sc, 1, EnvOptions(ris_mode="full", record=False), dtype=torch.float64)
    gen = torch.Generator().manual_seed(1)
    a = random_actions(env, gen)
    a = Actions(**{k: (v.to(torch.float64) if v.is_floating_point() else v) for k, v in a.__dict__.items()})
    plain = {key: getattr(a, key)[0].tolist() for key in ("hor", "ver", "ma", "vote", "slot")}
    plain["phases"] = a.phase[0].tolist()
    cells, levels = env.cells[0].tolist(), env.levels[0].tolist()
    want = env.step(a).reward[0].tolist()
    start = time.perf_counter()
    for _ in range(repeats):
        got = loop_step(sc, cells, levels, plain)
    per_step = (time.perf_counter() - start) / repeats
    agreement = max(abs(x - y) / abs(y) for x, y in zip(got, want, strict=True))
    return {"env_steps_per_s": 1.0 / per_step, "ms_per_step": 1e3 * per_step,
            "max_relative_difference_to_batched": agreement}


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--sizes", type=positive_ints, default="1,64,1024,4096", help="comma-separated batch sizes")
    parser.add_argument("--torchrl-sizes", type=optional_positive_ints, default="1024",
                        help="batch sizes of the TorchRL-env rows (paper; empty: none; needs the rl extra)")
    parser.add_argument("--scenarios", default="paper,dense_gts")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--seconds", type=positive_seconds, default=1.0,
                        help="minimum timed seconds per configuration")
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="timed runs per configuration (the median is reported)")
    args = parser.parse_args(argv)
    check_device(args.device, PROG, "--device")
    args.scenarios = ",".join(names(args.scenarios, family_names(), PROG, "--scenarios"))
    args.modes = ",".join(names(args.modes, MODES, PROG, "--modes"))
    sizes = args.sizes
    result: dict[str, object] = {
        "benchmark": "env_throughput",
        "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
                    "python": platform.python_version(), "processor": platform.machine(), "device": args.device,
                    "gpu": torch.cuda.get_device_name() if args.device.startswith("cuda") else None},
        "dtype": "float32", "record": False,
        "goals_paper_B4096": {"aligned": 200_000, "gradient": 200_000, "full": 50_000, "vs_loop": 100},
        "runs": [],
    }
    loops: dict[str, dict[str, object]] = {}
    for name in args.scenarios.split(","):
        sc = load_scenario(name, 0)
        loops[name] = time_loop(sc, repeats=10)
        for mode in args.modes.split(","):
            for b in sizes:
                run = {"scenario": name, "mode": mode,
                       **time_batched(sc, mode, b, args.device, args.seconds, repeats=args.repeats)}
                run["vs_loop"] = run["env_steps_per_s"] / loops[name]["env_steps_per_s"]  # type: ignore[operator]
                result["runs"].append(run)  # type: ignore[union-attr]
    result["loop_reference"] = loops
    checks = {}
    for run in result["runs"]:  # type: ignore[union-attr]
        if run["scenario"] == "paper" and run["B"] == 4096:
            goal = result["goals_paper_B4096"][run["mode"]]  # type: ignore[index]
            checks[run["mode"]] = {"env_steps_per_s": run["env_steps_per_s"], "goal": goal,
                                   "met": run["env_steps_per_s"] >= goal, "vs_loop": run["vs_loop"],
                                   "vs_loop_met": run["vs_loop"] >= 100}
    result["paper_B4096"] = checks
    if "paper" in args.scenarios.split(",") and 4096 in sizes:
        sc = load_scenario("paper", 0)
        result["paper_B4096_with_graphs"] = {
            mode: time_batched(sc, mode, 4096, args.device, args.seconds, graph=True, repeats=args.repeats)
            for mode in args.modes.split(",")}
    torchrl_sizes = args.torchrl_sizes
    if torchrl_sizes:
        sc = load_scenario("paper", 0)
        result["torchrl_vs_batched"] = [time_torchrl_vs_batched(sc, mode, b, args.device, args.seconds, args.repeats)
                                        for mode in args.modes.split(",") for b in torchrl_sizes]
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
