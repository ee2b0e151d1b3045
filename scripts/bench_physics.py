"""Physics benchmark: raw mj_step rate of the 4-robot lab vs the fig2i rollout without and with recording,
and the sweep's throughput (trials/s, adg under moderate disturbances) on 1 and 2 worker processes.

    python scripts/bench_physics.py [--repeats 5] [--graph fig2i] [--policy PATH] [--sweep-trials 40]

The policy: ``--policy``, else the preset's shipped policy, else (while none is shipped) the
exact planner's optimal open-loop plan (``sim2real.plan.PlanPolicy``), labelled as such.

All ratios come from this one run (runs are interleaved, medians reported), as multiples of real
time (simulated seconds per wall-clock second). Goals: rollout with recording >= 100x real time,
recording overhead <= 30 %, and 200 fig2i sweep trials of one mode without recording in under
3 minutes (the projection from the measured 2-worker rate).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from gvdn import RelationalNetwork
from gvdn.errors import GvdnError
from gvdn_lab.layout import GridLayout
from sim2real.cli import ResolvedPolicy, resolve_policy
from sim2real.lab import Lab, LabConfig
from sim2real.plan import PlanPolicy
from sim2real.recording import Recorder
from sim2real.rollout import RolloutConfig, run_rollout
from sim2real.sweep import Mode, SweepConfig, parse_level, run_sweep


def raw_step_rate(*, seconds: float = 20.0) -> tuple[float, float]:
    """(mj_step calls per second, real-time factor) of the 4-robot lab, robots driving slow arcs."""
    lab = Lab(LabConfig())
    lab.set_wheel_speeds(np.full(4, 2.0), np.full(4, 2.2))
    n = round(seconds / lab.model.opt.timestep)
    start = time.perf_counter()
    mujoco.mj_step(lab.model, lab.data, nstep=n)
    wall = time.perf_counter() - start
    return n / wall, seconds / wall


def timed_rollout(policy, *, record: bool, out: Path) -> tuple[float, float]:
    """(simulated seconds, wall seconds) of one full rollout, scene build and file write included."""
    start = time.perf_counter()
    recorder = Recorder(out, layout=GridLayout(), n_agents=policy.n_agents, name="bench") if record else None
    try:
        report = run_rollout(policy=policy, config=RolloutConfig(), hooks=recorder)
    finally:
        if recorder is not None:
            recorder.close()
    return report.sim_time, time.perf_counter() - start


def sweep_rate(graph: str, policy: str | None, *, trials: int, workers: int, out: Path) -> tuple[float, float]:
    """(trials per wall second, simulated seconds per trial) of ``sweep-physics`` itself (adg, moderate,
    no recording), start-up of the worker pool included."""
    config = SweepConfig(out=str(out), graph=graph, policy=policy, trials=trials, modes=(Mode("adg"),),
                         levels=(parse_level("moderate"),), workers=workers, record=False)
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):  # its table and bar
        run_sweep(config, argv=["bench"])
    wall = time.perf_counter() - start
    makespans = [json.loads(line)["summary"]["makespan"] or 0.0 for line in (out / "trials.jsonl").open()]
    return trials / wall, statistics.mean(makespans)


def main() -> None:
    """Run the benchmark and print the rates, the recording overhead and whether the goals are met."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--graph", default="fig2i")
    parser.add_argument("--policy", help="trained policy file (default: the shipped policy, else the optimal plan)")
    parser.add_argument("--sweep-trials", type=int, default=40, help="trials per sweep measurement (default 40)")
    args = parser.parse_args()
    try:
        resolved = resolve_policy(args.graph, args.policy)
    except GvdnError as exc:
        if args.policy is not None or not str(exc).startswith("no trained policy"):
            raise
        network = RelationalNetwork.parse(args.graph)
        plan = PlanPolicy.optimal(network)
        resolved = ResolvedPolicy(plan, network, f"{plan.label}: no shipped policy yet, not a trained policy")
    network: RelationalNetwork = resolved.network
    print(f"network {args.graph} ({network.n_agents} agents), policy: {resolved.label}")
    steps_per_s, raw_rtf = [], []
    plain, recorded = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.rrd"
        timed_rollout(resolved.policy, record=True, out=out)  # warm-up (imports, first compile)
        for _ in range(args.repeats):
            rate, rtf = raw_step_rate()
            steps_per_s.append(rate)
            raw_rtf.append(rtf)
            sim, wall = timed_rollout(resolved.policy, record=False, out=out)
            plain.append((sim, wall))
            sim, wall = timed_rollout(resolved.policy, record=True, out=out)
            recorded.append((sim, wall))
        size = out.stat().st_size
    sim_time = plain[0][0]
    wall_plain = statistics.median(w for _, w in plain)
    wall_rec = statistics.median(w for _, w in recorded)
    overhead = wall_rec / wall_plain - 1
    timestep = LabConfig().timestep
    print(f"time step {timestep * 1000:g} ms, control {RolloutConfig().control_rate:g} Hz, "
          f"recording {RolloutConfig().record_rate:g} Hz; rollout = {sim_time:.1f} s simulated; "
          f"medians of {args.repeats}")
    rows = [
        ("raw mj_step, 4-robot lab", f"{statistics.median(steps_per_s):,.0f} steps/s",
         f"{statistics.median(raw_rtf):.0f}x"),
        ("rollout, no recording", f"{wall_plain:.3f} s wall", f"{sim_time / wall_plain:.0f}x"),
        ("rollout, with recording", f"{wall_rec:.3f} s wall", f"{sim_time / wall_rec:.0f}x"),
    ]
    for name, a, b in rows:
        print(f"  {name:28s} {a:>20s} {b:>8s} real time")
    print(f"  recording overhead {overhead * 100:+.0f} %   (.rrd {size / 1e6:.2f} MB)")
    print(f"  rollout / raw physics limit: {sim_time / wall_rec / statistics.median(raw_rtf) * 100:.0f} %")
    raw = statistics.median(raw_rtf)
    sweep = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            sweep[workers] = sweep_rate(args.graph, args.policy, trials=args.sweep_trials, workers=workers,
                                        out=Path(tmp) / f"w{workers}")
    print(f"sweep-physics, adg, moderate disturbances, no recording, {args.sweep_trials} trials "
          f"(mean {sweep[1][1]:.1f} s simulated per trial):")
    for workers, (rate, sim) in sweep.items():
        print(f"  {workers} worker(s): {rate:5.2f} trials/s = {rate * sim:.0f}x real time "
              f"({rate * sim / raw * 100:.0f} % of raw mj_step on one core); 200 trials in {200 / rate:.0f} s")
    ok_speed = sim_time / wall_rec >= 100
    ok_overhead = overhead <= 0.30
    ok_sweep = 200 / sweep[2][0] < 180
    print(f"goals: >= 100x with recording: {'met' if ok_speed else 'NOT met'}; "
          f"recording <= 30 %: {'met' if ok_overhead else 'NOT met'}; "
          f"200 sweep trials < 3 min on 2 workers: {'met' if ok_sweep else 'NOT met'}")


if __name__ == "__main__":
    main()
