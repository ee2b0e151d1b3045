"""Trainer speed: run-episodes/s of the batched trainer at R = 1, 10, 30, 90 (4 agents),
as multiples of the naive one-run-at-a-time VDN (``naive_vdn.py``), as a fraction of this
machine's fp32 matmul rate, against the kernel ceiling (the same R's update kernels alone,
timed on random data) and against the hardware bound (those matmuls at the large-matmul rate,
plus fused Adam): all measured in the same run (the machine is shared).

    python scripts/bench_train.py [--runs 1 10 30 90] [--threads 1] [--episodes 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from naive_vdn import NaiveVDN

from gvdn import RelationalNetwork
from gvdn.config import TrainConfig
from gvdn.qnets import backward, forward
from gvdn.trainer import BatchTrainer, Run


def _seconds_per_call(fn: Callable[[], None], reps: int = 20) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - start) / reps


def matmul_gflops(threads: int, n: int = 2048, reps: int = 8) -> float:
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / _seconds_per_call(lambda: a @ b, reps) / 1e9


def flops_per_run_episode(config: TrainConfig, n_agents: int, obs_dim: int) -> float:
    """The paper's protocol's arithmetic: forward + backward (2x) of every update, per agent."""
    h, a = config.hidden, 5
    forward = 2 * config.batch_size * (obs_dim * h + h * h + h * a)
    return 3 * forward * config.updates_per_episode * n_agents


def _random_nets(config: TrainConfig, n_nets: int, obs_dim: int) -> dict[str, torch.Tensor]:
    h = config.hidden
    return {"w1": torch.randn(n_nets, obs_dim, h), "b1": torch.randn(n_nets, 1, h), "w2": torch.randn(n_nets, h, h),
            "b2": torch.randn(n_nets, 1, h), "w3": torch.randn(n_nets, h, 5), "b3": torch.randn(n_nets, 1, 64)}


def kernel_ceiling(config: TrainConfig, n_runs: int, n_agents: int, obs_dim: int) -> tuple[float, float]:
    """Run-episodes/s if an episode cost nothing but its updates' kernels: the stacked forward,
    the hand-written backward and fused Adam on random data (no env, replay, acting or Python loop).

    Also returns the seconds of one fused Adam step alone (memory-bound: it reads and writes
    every parameter and both moments), which ``hardware_bound`` needs.
    """
    params = _random_nets(config, n_runs * n_agents, obs_dim)
    opt = torch.optim.Adam(params.values(), lr=1e-3, fused=True)
    x, dq = torch.randn(n_runs * n_agents, config.batch_size, obs_dim), torch.randn(n_runs * n_agents,
                                                                                  config.batch_size, 5)

    def update() -> None:
        for k, g in backward(params, forward(params, x), dq).items():
            params[k].grad = g
        opt.step()

    ceiling = n_runs / (_seconds_per_call(update) * config.updates_per_episode)
    return ceiling, _seconds_per_call(opt.step)


def hardware_bound(config: TrainConfig, n_runs: int, flops: float, peak_gflops: float, adam_s: float) -> float:
    """Run-episodes/s if every update's matmuls ran at the large-matmul rate and nothing else
    cost time but fused Adam: no fp32 implementation on torch's kernels can beat it here (only a
    custom kernel that kept the Adam state in cache, or lower-precision matmuls, could)."""
    per_update = n_runs * flops / config.updates_per_episode / (peak_gflops * 1e9) + adam_s
    return n_runs / (per_update * config.updates_per_episode)


def bf16_probe(config: TrainConfig, n_nets: int) -> tuple[float, float, float]:
    """Seconds of one forward layer-2 ``bmm`` of ``n_nets`` nets in fp32 and in bf16, and of casting
    those weights to bf16 (a bf16 trainer would have to, after every Adam step)."""
    h = config.hidden
    a, w = torch.randn(n_nets, config.batch_size, h), torch.randn(n_nets, h, h)
    a16, w16 = a.bfloat16(), w.bfloat16()
    return (_seconds_per_call(lambda: torch.bmm(a, w)), _seconds_per_call(lambda: torch.bmm(a16, w16)),
            _seconds_per_call(lambda: w.bfloat16()))


def naive_rate(network: RelationalNetwork, episodes: int) -> float:
    torch.set_num_threads(1)
    agent = NaiveVDN(network)
    for _ in range(5):
        agent.episode(0.5)
    start = time.perf_counter()
    for _ in range(episodes):
        agent.episode(0.5)
    return episodes / (time.perf_counter() - start)


def batched_rate(config: TrainConfig, network: RelationalNetwork, n_runs: int, episodes: int) -> float:
    trainer = BatchTrainer(config, [Run(network, s) for s in range(n_runs)])
    trainer.train(until=40)  # past warm-up, moments and buffers filled a little
    start = time.perf_counter()
    trainer.train(until=40 + episodes)
    return n_runs * episodes / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, nargs="+", default=[1, 10, 30, 90])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--episodes", type=int, default=20, help="timed episodes per measurement")
    p.add_argument("--target-rule", default="every", choices=["every", "except"])  # every 20 episodes (default)
    args = p.parse_args()
    network = RelationalNetwork.preset("fig2i")
    # The paper's protocol, as the naive baseline runs it: own-position observations and plain
    # (not double) Q-learning targets, so both do the same arithmetic.
    config = dataclasses.replace(TrainConfig(episodes=10_000), threads=args.threads, target_rule=args.target_rule,
                                 full_observable=False, double_q=False)
    peak = matmul_gflops(args.threads)
    naive = naive_rate(network, max(args.episodes, 20))
    flops = flops_per_run_episode(config, 4, 3)
    print(f"fp32 matmul (2048^2, {args.threads} thread(s)): {peak:.0f} GFLOP/s")
    print(f"naive VDN, 4 agents, one run: {naive:.1f} run-episodes/s")
    print(f"protocol arithmetic: {flops / 1e6:.0f} MFLOP per 4-agent run-episode\n")
    print("kernel ceiling: the updates' kernels alone (forward, backward, fused Adam on random data)")
    print("hardware bound: the updates' matmuls at the 2048^2 matmul rate, plus fused Adam's time\n")
    print("| runs R | run-episodes/s | x naive | GFLOP/s | % of matmul | kernel ceiling (x naive) | % of ceiling "
          "| hardware bound (x naive) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in args.runs:
        rate = batched_rate(config, network, r, args.episodes)
        ceiling, adam_s = kernel_ceiling(config, r, 4, 3)
        bound = hardware_bound(config, r, flops, peak, adam_s)
        gflops = rate * flops / 1e9
        print(f"| {r} | {rate:.0f} | {rate / naive:.1f} | {gflops:.1f} | {100 * gflops / peak:.0f} % | "
              f"{ceiling:.0f} ({ceiling / naive:.1f}) | {100 * rate / ceiling:.0f} % | "
              f"{bound:.0f} ({bound / naive:.1f}) |", flush=True)
    fp32, bf16, cast = bf16_probe(config, max(args.runs) * 4)
    print(f"\nlayer-2 bmm of {max(args.runs) * 4} nets: fp32 {1e3 * fp32:.2f} ms, bf16 {1e3 * bf16:.2f} ms "
          f"({fp32 / bf16:.1f}x), casting the weights to bf16 {1e3 * cast:.2f} ms")


if __name__ == "__main__":
    main()
