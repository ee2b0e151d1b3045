"""``rollout-physics``: play a grid policy with MuJoCo robots in the lab replica, judge it, record it.

    rollout-physics --graph fig2i [--policy PATH] [--out NAME.rrd] [--cell-size M]
                    [--execution barrier|period|adg] [--step-period S] [--controller create3|tb4-nav2]
                    [--disturb nominal|moderate|harsh|FILE.toml] [--min-clearance M] [--seed N] [--strict]

Writes the Rerun recording (``--out``; by default named after the network and every choice that
differs from the defaults, so different runs never share a file) and a JSON report next to it; a report
that another command wrote is not replaced without ``--force``. Prints a progress line per grid step,
the summary table and the verdict (every contact and clearance violation named).
Bad input: one ``error:`` line and exit status 2; ``--strict`` exits 1 on an unsafe, stalled,
diverging or late run.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from gvdn import load_policy
from gvdn.checkpoint import atomic_write_json, check_output_file, read_json_file, sha256_file
from gvdn.cli.common import ArgumentParser, add_dataclass_flags, dataclass_overrides, run_cli
from gvdn.errors import GvdnError, one_line
from gvdn.policy import shipped_policy_path
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from gvdn_lab.executor import layout_of
from gvdn_lab.facts import DEFAULT_CELL_SIZE
from sim2real.controller import PROFILES
from sim2real.disturbances import LEVELS, load_disturbances
from sim2real.executor import load_schedule
from sim2real.lab import robot_outline, warn_if_untested_mujoco
from sim2real.lab_bundle import is_plan_folder
from sim2real.layout import layout_from
from sim2real.live import add_live_flags, live_from
from sim2real.plan import PolicyLike
from sim2real.recording import Recorder, viewer_hint
from sim2real.report import RolloutReport, StepRecord
from sim2real.rollout import DEFAULT_EXECUTION, EXECUTIONS, RolloutConfig, check_passable, run_rollout, run_schedule

CONFIG_FLAGS = ("execution", "step_period", "step_timeout", "controller", "min_clearance", "record_rate", "seed",
                "goal_tolerance", "ignore_error_budget")
"""The RolloutConfig fields that are rollout-physics flags (their help is the field's docstring)."""


@dataclass(frozen=True)
class ResolvedPolicy:
    """The policy a run plays, the network it is judged on, and how the run labels the policy."""

    policy: PolicyLike
    network: RelationalNetwork
    label: str
    note: str = ""


def add_plan_flags(p: argparse.ArgumentParser) -> None:
    """The flags that choose what is played and where: ``--graph``, ``--policy``, ``--layout``, ``--cell-size``
    (``rollout-physics``, ``sweep-physics``, ``export-schedule``)."""
    p.add_argument("--graph", help="relational network: preset fig2a..fig2i, a file, or a string such as "
                   "'R->R, B->B' (default: the --policy file's network, else fig2i)")
    p.add_argument("--policy", help="trained policy file from train-grid (default: the preset's shipped policy)")
    p.add_argument("--layout", help="layout TOML: cell size, origin, map frames, measured cell centres per robot")
    p.add_argument("--cell-size", type=float,
                   help=f"grid cell size in metres (default {DEFAULT_CELL_SIZE:g}, or the layout file's)")


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="rollout-physics",
        description="Drive MuJoCo TurtleBot4-like robots through the Switch grid with a trained G-VDN policy; "
        "check timing and collisions; write a Rerun recording and a JSON report.",
    )
    add_plan_flags(p)
    p.add_argument("--schedule", help="an export-schedule folder (or its schedule.json) to execute instead of a "
                   "policy: its own plan and layout, with the adg executor (a plan folder only as exported)")
    p.add_argument("--allow-modified-plan", action="store_true",
                   help="simulate a --schedule plan folder whose files differ from its manifest (research only)")
    p.add_argument("--out", help="recording path (default: the network's name and every non-default choice, "
                   "fig2i.rrd, fig2i-harsh-s36.rrd); the report goes to the same name .json")
    p.add_argument("--report", help="JSON report path (default: --out with .json)")
    p.add_argument("--no-record", action="store_true", help="skip the Rerun recording")
    add_live_flags(p)
    p.add_argument("--disturb", default="nominal",
                   help=f"disturbances: {', '.join(LEVELS)} or a TOML file (default nominal)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 on a contact, a clearance below --min-clearance, a stall, a divergence or a late move")
    p.add_argument("--quiet", action="store_true", help="no per-step progress lines")
    p.add_argument("--force", action="store_true", help="replace outputs that another run wrote")
    add_dataclass_flags(p, RolloutConfig, only=CONFIG_FLAGS,
                        choices={"execution": list(EXECUTIONS), "controller": list(PROFILES)})
    return p


def _no_policy(graph: str) -> GvdnError:
    return GvdnError(f"no trained policy for {graph}: train one with train-grid and pass --policy PATH")


def resolve_policy(graph: str | None, policy_path: str | None) -> ResolvedPolicy:
    """The trained policy to run: the ``--policy`` file, else the preset's shipped policy.

    ``graph`` None means the policy file's own network (fig2i without a file). A network
    with no shipped policy (custom, or not shipped yet) raises the "no trained policy" error.
    """
    if policy_path is not None:
        policy = load_policy(policy_path)
        trained_on = policy.network
        if graph is None:
            return ResolvedPolicy(policy, trained_on, f"trained policy {policy_path}")
        network = RelationalNetwork.parse(graph)
        if policy.n_agents != network.n_agents:
            raise GvdnError(
                f"policy {policy_path} has {policy.n_agents} agents but network {graph} has {network.n_agents}"
            )
        note = "" if trained_on == network else f"note: the policy was trained on {trained_on!r}, not on {graph}"
        return ResolvedPolicy(policy, network, f"trained policy {policy_path}", note)
    graph = "fig2i" if graph is None else graph
    network = RelationalNetwork.parse(graph)
    shipped = shipped_policy_path(graph)  # None for a non-preset network or a preset with no shipped policy
    if shipped is None:
        raise _no_policy(graph)
    return ResolvedPolicy(load_policy(shipped), network, f"shipped policy {network.label}")


def _schedule_source(schedule: dict, path: str) -> ResolvedPolicy:
    """What a schedule run reports as its policy and network (it plays no policy: the plan is the schedule's)."""
    net = schedule["network"]
    network = RelationalNetwork(net["weights"], net["names"], label=net.get("label"), warn=False)
    return ResolvedPolicy(policy=None, network=network,  # type: ignore[arg-type]
                          label=f"schedule {path} ({one_line(schedule['policy']['label'])[:200]})")


def output_stem(label: str | None) -> str:
    """The default output name for a network label: the label when it is a plain name (``fig2i``), else
    ``rollout``. A label read from a policy file never chooses a folder (``/some/dir/settings``)."""
    return label if label and re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}", label) else "rollout"


def run_name(label: str | None, args: argparse.Namespace, config: RolloutConfig) -> str:
    """The default output name of a run: the network's name, then every choice that differs from the
    defaults, so that different runs never share a name (``fig2i``, ``fig2i-moderate-s3``,
    ``fig2i-schedule-lab``, ``fig2b-run-0-period4-tb4-nav2``). Names from files are reduced to safe
    characters; a label read from a policy file never chooses a folder."""
    def safe(text: str) -> str:
        return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._")[:40] or "x"

    parts = [output_stem(label)]
    if args.schedule is not None:
        parts.append("schedule")
    if args.policy is not None:
        parts.append(safe(Path(args.policy).stem))
    if args.layout is not None:
        parts.append(safe(Path(args.layout).stem))
    if args.cell_size is not None:
        parts.append(f"cell{args.cell_size:g}")
    if config.execution != DEFAULT_EXECUTION:
        parts.append(config.label.replace(":", ""))
    if config.controller != RolloutConfig.controller:
        parts.append(config.controller)
    if args.disturb != "nominal":
        parts.append(args.disturb if args.disturb in LEVELS else safe(Path(args.disturb).stem))
    if config.seed != RolloutConfig.seed:
        parts.append(f"s{config.seed}")
    if config.min_clearance != RolloutConfig.min_clearance:
        parts.append(f"clear{config.min_clearance:g}")
    if config.step_timeout != RolloutConfig.step_timeout:
        parts.append(f"timeout{config.step_timeout:g}")
    if config.goal_tolerance is not None:
        parts.append(f"tol{config.goal_tolerance:g}")
    if config.ignore_error_budget:
        parts.append("nobudget")
    return "-".join(parts)


PRESENTATION_FLAGS = ("--force", "--strict", "--quiet")
"""Flags that change what is printed or the exit status, not the run."""


def _command_words(command: object) -> list[str]:
    """A recorded command's words after the program's name, less the presentation flags: two runs whose
    words are equal are the same run (the simulation is deterministic)."""
    return [w for w in str(command).split()[1:] if w not in PRESENTATION_FLAGS]


def input_digests(files: dict[str, str | None]) -> dict[str, str | None]:
    """flag -> sha256 of the file it names (a folder: its ``schedule.json`` or a bag's ``metadata.yaml``), so
    that the same command over changed inputs counts as another run; None for what is not a file."""
    out: dict[str, str | None] = {}
    for flag, value in files.items():
        if value is None:
            continue
        path = Path(value)
        for inner in ("schedule.json", "metadata.yaml"):
            if path.is_dir() and (path / inner).is_file():
                path = path / inner
        try:
            out[flag] = sha256_file(path) if path.is_file() else None
        except (GvdnError, OSError):
            out[flag] = None
    return out


def refuse_writing_inputs(outputs: dict[str, Path | None], inputs: dict[str, str | None]) -> None:
    """Refuse an output that is one of the command's own inputs, or lies inside an input folder (a plan folder:
    its manifest would no longer hold), whatever ``--force`` says: a run never overwrites what it reads."""
    for flag, out in outputs.items():
        if out is None:
            continue
        target = out.resolve()
        for source, given in inputs.items():
            if given is None:
                continue
            read = Path(given).resolve()
            if read.is_file() and is_plan_folder(read.parent):
                read = read.parent  # a plan's schedule.json: the whole plan is read (its manifest covers it)
            if target == read or (read.is_dir() and read in target.parents):
                raise GvdnError(f"{flag} {out} would overwrite {'' if target == read else 'a file in '}{source} "
                                f"{given}, an input of this command: choose another {flag}")


def refuse_another_runs_outputs(out: Path | None, report_path: Path, *, command: str,
                                inputs: dict[str, str | None] | None = None) -> None:
    """Refuse to replace a report (and its recording) that another run made: another command, or the same
    command over changed input files (``inputs``: ``input_digests``); the same run may rewrite its own
    outputs (a rerun gives the same run). ``--force`` skips this check."""
    if report_path.exists():
        try:
            run = read_json_file(report_path, what="report")["run"]
            made_by, made_from = run["command"], run.get("inputs", {})
        except (GvdnError, KeyError, TypeError, AttributeError):
            made_by, made_from = None, None
        if made_by is None or _command_words(made_by) != _command_words(command):
            by = f" (made by: {made_by})" if made_by else ""
            raise GvdnError(f"{report_path} holds another run{by}: name this one with --out, or pass --force")
        if made_from != (inputs or {}):
            changed = sorted(k for k in set(made_from or {}) | set(inputs or {})
                             if (made_from or {}).get(k) != (inputs or {}).get(k))
            raise GvdnError(f"{report_path} holds a run of the same command over other input files "
                            f"({', '.join(changed)} changed): name this one with --out, or pass --force")
    elif out is not None and out.exists():
        raise GvdnError(f"{out} exists without this run's report {report_path}: name this run with --out, "
                        "or pass --force")


def _check_writable(path: Path) -> None:
    """Fail early, with one line, when ``path`` cannot be written; creates nothing that stays behind."""
    check_output_file(path)  # a link, a device or a FIFO is refused, never replaced
    if path.is_dir() or not path.name:
        raise GvdnError(f"cannot write {path}: it is a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.",
                                         suffix=".probe"):
            pass
    except OSError as exc:
        raise GvdnError(f"cannot write {path}: {exc.strerror or exc}") from None


def _progress(k: int, r: StepRecord) -> None:
    arrivals = " ".join(f"{n}:{a:.2f}s" if a is not None else f"{n}:never" for n, a in r.arrival.items())
    extra = []
    if r.blocked:
        extra.append("blocked " + ",".join(r.blocked))
    if r.followers:
        extra.append("follow " + ",".join(f"{a}<-{b}" for a, b in r.followers))
    if r.waits:
        extra.append("waited " + ",".join(f"{n} {w:.1f}s" for n, w in r.waits.items()))
    if r.late:
        extra.append("LATE " + ",".join(r.late))
    print(f"  step {k:2d}  {r.start:6.2f}-{r.end:6.2f}s  moved [{arrivals}]  {'  '.join(extra)}", flush=True)


def summary_table(report: RolloutReport) -> str:
    """The end-of-run table: per robot, grid vs physics; then the totals and the verdict."""
    names = list(report.grid_arrival_step)
    rows = [("robot", "grid arrival", "physics arrival", "arrived at", "crossing (grid)", "crossing (physics)",
             "mean move s", "waited s")]
    for name in names:
        moves = [m for m in report.moves if m.robot == name]
        times = [m.done - m.released for m in moves if m.done is not None and m.released is not None]
        mean = f"{sum(times) / len(times):.2f}" if times else "-"
        waited = f"{sum(m.wait for m in moves):.1f}"

        def pos(order: list[str], name: str = name) -> str:
            """1-based place of ``name`` in a crossing order, or '-'."""
            return str(order.index(name) + 1) if name in order else "-"

        at = report.arrival_time[name]
        rows.append((name, str(report.grid_arrival_step[name] or "-"), str(report.physics_arrival_step[name] or "-"),
                     "-" if at is None else f"{at:.1f} s", pos(report.grid_crossing_order),
                     pos(report.physics_crossing_order), mean, waited))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    makespan = "never (stalled)" if report.makespan is None else f"{report.makespan:.1f} s"
    contacts = f"contacts {report.collisions} (robot-robot {report.robot_collisions})"
    speed = f"   real-time factor {report.real_time_factor:.0f}x"
    lines += [
        "",
        f"execution {report.mode}, controller {report.controller}   grid steps {len(report.steps)}   "
        f"makespan {makespan}   wall {report.wall_time:.2f} s{speed}",
        f"{contacts}   clearance violations "
        f"{len(report.violations)} (< {report.min_clearance:g} m)   "
        f"min robot clearance {report.min_robot_clearance:.3f} m   min wall clearance {report.min_wall:.3f} m",
        f"divergences {report.divergences}   late moves {report.late_moves}   "
        f"goals re-sent {sum(m.retries for m in report.moves)}"
        + f"   releases into an occupied cell {report.overlapping_releases}",
        f"crossing order: grid {', '.join(report.grid_crossing_order) or '(nobody crossed)'} | physics "
        f"{', '.join(report.physics_crossing_order) or '(nobody crossed)'}",
    ]
    if report.error_budget:
        lines.append(report.error_budget["line"])
    lines += verdict_lines(report)
    if report.warnings:
        lines.append(f"MuJoCo warnings: {report.warnings}")
    return "\n".join(lines)


def verdict_document(report: RolloutReport, *, disturb: str) -> str:
    """The recording's verdict view (markdown): the verdict and every finding with its time, the run's options,
    makespan and minimum clearances (what a person needs to judge the run without the terminal)."""
    makespan = "never (stalled)" if report.makespan is None else f"{report.makespan:.1f} s"
    period = f" (period {report.step_period:g} s)" if report.step_period else ""
    lines = ["# " + verdict_lines(report)[-1], ""]
    lines += [f"- {line}" for line in verdict_lines(report)[:-1]]
    lines += ["", "| run | |", "|---|---|", f"| graph | {report.graph} |", f"| policy | {one_line(report.policy)} |",
              f"| execution | {report.mode}{period} |", f"| controller | {report.controller} |",
              f"| disturbances | {one_line(disturb)} |", f"| seed | {report.seed} |",
              f"| cell | {report.cell_size:g} m |", f"| makespan | {makespan} |",
              f"| contacts | {report.collisions} (robot-robot {report.robot_collisions}) |",
              f"| clearance violations (< {report.min_clearance:g} m) | {len(report.violations)} |",
              f"| min robot clearance | {report.min_robot_clearance:.3f} m |",
              f"| min wall clearance | {report.min_wall:.3f} m |",
              f"| crossing order | grid {', '.join(report.grid_crossing_order) or '-'}; physics "
              f"{', '.join(report.physics_crossing_order) or '-'} |"]
    if report.error_budget:
        lines += ["", report.error_budget["line"]]
    return "\n".join(lines) + "\n"


def verdict_lines(report: RolloutReport) -> list[str]:
    """UNSAFE / STALLED / DIVERGED / LATE lines naming who, where and when; one AGREES line for a clean run."""
    out = [f"UNSAFE {iv.describe('contact')}" for iv in report.contacts]
    out += [f"UNSAFE {iv.describe('clearance')} (< {report.min_clearance:g} m)" for iv in report.violations]
    if report.stall is not None:
        out.append(f"STALLED at {report.stall.time:.1f} s ({report.stall.reason}; last progress at "
                   f"{report.stall.since:.1f} s): {report.stall.describe()}")
    out += [f"DIVERGED {d['robot']} at step {d['step']} ({d['time']:.1f} s): {d['reason']}, {d['distance']:.3f} m "
            "from the cell's centre" for d in report.divergence]
    late = [m for m in report.moves if m.late_by is not None]
    if late:
        worst = max(late, key=lambda m: m.late_by or 0.0)
        out.append(f"LATE {len(late)} move(s) after their slot; worst {worst.robot} at step {worst.step}, "
                   f"{worst.late_by:.2f} s late")
    if report.agrees and not late:
        out.append("verdict: SAFE and AGREES with the grid (same crossing order and arrival steps)")
    elif report.agrees:
        out.append("verdict: SAFE and AGREES with the grid's order, but LATE")
    elif not report.unsafe and report.completed and not report.divergence:
        out.append("verdict: SAFE, but DIFFERS from the grid (crossing order or arrival steps)")
    else:
        out.append("verdict: " + ", ".join(w for w, bad in (("UNSAFE", report.unsafe),
                                                              ("STALLED", report.stall is not None),
                                                              ("DIVERGED", bool(report.divergence))) if bad))
    return out


def strict_failures(report: RolloutReport) -> list[str]:
    """What ``--strict`` fails on: contacts, clearance violations, a stall, divergences, late moves."""
    counts = (("contact(s)", report.collisions), ("clearance violation(s)", len(report.violations)),
              ("stall", int(report.stall is not None)), ("divergence(s)", report.divergences),
              ("late move(s)", report.late_moves))
    return [f"{n} {what}" for what, n in counts if n]


def run(argv: list[str] | None = None) -> int:
    """``rollout-physics`` itself: returns the exit status (0, or 1 for ``--strict`` failures).

    Bad input raises ``GvdnError`` (or ``OSError``); ``main`` turns those into one line and 2.
    """
    args = build_parser().parse_args(argv)
    warn_if_untested_mujoco()
    options = dataclass_overrides(args, RolloutConfig)
    schedule = None
    if args.schedule is not None:
        clash = [f for f, v in (("--graph", args.graph), ("--policy", args.policy), ("--layout", args.layout),
                                ("--cell-size", args.cell_size), ("--step-period", options.get("step_period")))
                 if v is not None]
        if clash or options.get("execution") not in (None, "adg"):
            drop = ", ".join(clash) or "--execution"
            raise GvdnError(f"--schedule brings its own plan, layout and execution: drop {drop}")
        schedule = load_schedule(args.schedule, allow_modified=args.allow_modified_plan)
    cell_size = args.cell_size
    # a simulation may drive a calibration no lab passes (the verdict then shows why); export holds the bound
    layout = layout_of(schedule) if schedule is not None else layout_from(args.layout, cell_size=cell_size,
                                                                          strict=False)
    config = RolloutConfig(**options, disturbances=load_disturbances(args.disturb))
    check_passable(layout, radius=robot_outline()[0], min_clearance=config.min_clearance)
    resolved = (resolve_policy(args.graph, args.policy) if schedule is None
                else _schedule_source(schedule, args.schedule))
    graph = args.graph if args.graph is not None else (resolved.network.label or "rollout")
    stem = output_stem(resolved.network.label)
    name = run_name(resolved.network.label, args, config)
    live = live_from(args)
    if live.on and args.no_record:
        raise GvdnError("--no-record writes no recording to show: drop --connect, --spawn or --serve")
    live.check()  # a bad URL, an absent viewer, a taken port: refused before the simulation
    out = None if args.no_record else Path(args.out or f"{name}.rrd")
    if out is not None:
        _check_writable(out)
    named = Path(args.out or f"{name}.rrd")  # with --no-record, --out still names the report
    report_path = Path(args.report) if args.report else named.with_suffix(".json")
    _check_writable(report_path)
    if out is not None and out.resolve() == report_path.resolve():
        raise GvdnError(f"the recording and the report would both be written to {out}: pass another --report")
    prov = provenance(argv)
    inputs = input_digests({"--policy": args.policy, "--layout": args.layout, "--schedule": args.schedule,
                            "--disturb": args.disturb if args.disturb not in LEVELS else None})
    refuse_writing_inputs({"--out": out, "--report": report_path},
                          {"--policy": args.policy, "--layout": args.layout, "--schedule": args.schedule,
                           "--disturb": args.disturb if args.disturb not in LEVELS else None})
    if not args.force:
        refuse_another_runs_outputs(out, report_path, command=prov["command"], inputs=inputs)

    print(f"rollout-physics: network {stem} ({resolved.network.n_agents} agents), policy: {resolved.label}")
    if resolved.note:
        print(resolved.note)
    print(f"lab: cell {layout.cell_size:g} m, execution {config.label}, controller {config.controller}, "
          f"disturbances {args.disturb}, seed {config.seed}" + (f", layout {args.layout}" if args.layout else ""))

    recorder = (Recorder(out, layout=layout, n_agents=resolved.network.n_agents, name=stem, network=resolved.network,
                         min_clearance=config.min_clearance) if out else None)
    if schedule is not None:
        report = run_schedule(schedule=schedule, config=config, hooks=recorder,
                              progress=None if args.quiet else _progress)
    else:
        report = run_rollout(policy=resolved.policy, config=config, layout=layout, hooks=recorder, graph=stem,
                             policy_label=resolved.label, progress=None if args.quiet else _progress)
    failed_recording = None
    if recorder is not None:
        recorder.verdict_text = verdict_document(report, disturb=args.disturb)
        try:
            recorder.close()  # written only after a complete rollout, atomically
        except (OSError, RuntimeError, GvdnError) as exc:  # a full disk: Rerun's writer thread dies
            failed_recording = f"cannot write the recording {out}: {exc}"
    report.recording = str(out) if out and failed_recording is None else None
    doc = report.to_dict()
    # provenance of this run; the rollout options, layout and grid env options are in doc["config"]
    doc["run"] = {**prov, "inputs": inputs, "graph": graph, "policy_file": args.policy, "layout_file": args.layout,
                  "schedule_file": args.schedule, "network": resolved.network.to_dict()}
    atomic_write_json(report_path, doc)
    if failed_recording is not None:
        raise GvdnError(f"{failed_recording}; the report is in {report_path}")
    print()
    print(summary_table(report))
    print(f"report: {report_path}")
    if out is not None:
        print(f"recording: {out}   {viewer_hint(out)}")
        live.show(out, say=lambda line: print(line, file=sys.stderr if line.startswith("warning") else sys.stdout,
                                              flush=True))
    if report.warnings:  # the simulation itself went wrong: nothing it says can be trusted
        print(f"FAILED: MuJoCo warnings {report.warnings}: the physics is not trustworthy", file=sys.stderr)
        return 1
    failures = strict_failures(report)
    if args.strict and failures:
        print(f"strict: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
