"""The trials file (``trials.jsonl``): one fsynced record per finished trial, and the resume state, read back
checked record by record."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from gvdn.checkpoint import (
    open_append,
    open_regular,
    read_bytes_file,
)
from gvdn.errors import GvdnError
from gvdn_lab.safe_files import unique_keys
from sim2real.sweep.config import SweepConfig

RECORD_BYTES = 4096
"""Far more than one ``trials.jsonl`` record takes: with ``MAX_TRIALS`` it caps what a resume reads."""

# The trial summary's fields and their JSON types, checked on every record read back.
_BOOL_KEYS = ("completed", "stalled", "unsafe", "near_miss", "order_agrees", "agrees_with_grid")
_INT_KEYS = ("grid_steps", "collisions", "robot_robot_collisions", "clearance_violations", "divergences",
             "overlapping_releases",
             "late_moves", "retries")
_NUM_KEYS = ("makespan", "min_robot_clearance", "min_wall_clearance", "real_time_factor")  # number or null (inf)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def check_record(rec: Any, config: SweepConfig) -> str | None:
    """Why ``rec`` is not a trial record of this sweep (None: it is one)."""
    if not isinstance(rec, dict):
        return "not an object"
    want = {"sweep", "mode", "level", "trial", "seed", "summary", "makespan", "min_clearance", "wall_s"}
    if set(rec) != want:
        return f"its fields are {sorted(rec)}, not {sorted(want)}"
    if rec["sweep"] != config.digest:
        return (f"it is a trial of another sweep (its sweep digest {str(rec['sweep'])[:20]!r} is not this sweep's "
                f"{config.digest!r}: another graph, policy, layout, controller or level)")
    if rec["mode"] not in [m.label for m in config.modes]:
        return f"mode {rec['mode']!r} is not one of this sweep's"
    if rec["level"] not in [lv.label for lv in config.levels]:
        return f"level {rec['level']!r} is not one of this sweep's"
    t = rec["trial"]
    if not (isinstance(t, int) and not isinstance(t, bool) and 0 <= t < config.trials):
        return f"trial {t!r} is not in 0..{config.trials - 1}"
    if not (isinstance(rec["seed"], int) and not isinstance(rec["seed"], bool) and rec["seed"] == config.seed + t):
        return f"seed {rec['seed']!r} is not {config.seed + t}"
    s = rec["summary"]
    if not isinstance(s, dict):
        return "summary is not an object"
    for keys, ok, kind in ((_BOOL_KEYS, lambda v: isinstance(v, bool), "true/false"),
                           (_INT_KEYS, lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                            "a count"),
                           (_NUM_KEYS, lambda v: v is None or _is_num(v), "a number or null")):
        for k in keys:
            if k not in s:
                return f"summary has no {k}"
            if not ok(s[k]):
                return f"summary {k} is {s[k]!r}, not {kind}"
    for k in ("makespan", "min_clearance"):
        if not (rec[k] is None or _is_num(rec[k])):
            return f"{k} is {rec[k]!r}, not a number or null"
    if rec["makespan"] != s["makespan"]:
        return "makespan differs from the summary's"
    if not (_is_num(rec["wall_s"]) and 0 <= rec["wall_s"] <= 86400):
        return "wall_s is not a number of seconds a trial takes (0 to a day)"
    return None


def read_trials(path: Path, config: SweepConfig) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The finished trials of ``trials.jsonl`` by (mode, level, trial). A torn last line (an interrupted
    write) is cut off the file; any other bad line is refused, so nothing unchecked is trusted."""
    if not os.path.lexists(path):
        return {}
    limit = RECORD_BYTES * config.trials * len(config.modes) * len(config.levels) + 2**20
    data = read_bytes_file(path, what="trial log", max_bytes=limit, follow_links=False)  # a FIFO or a link: refused
    lines = data.split(b"\n")
    good_end = len(data) if data.endswith(b"\n") or not data else len(data) - len(lines[-1])
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    for no, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        torn = no == len(lines) and not data.endswith(b"\n")
        try:
            rec = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant, object_pairs_hook=unique_keys)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            if torn:
                break
            why = "nested too deeply" if isinstance(exc, RecursionError) else exc
            raise GvdnError(f"{path} line {no} is not a JSON trial record ({why}); remove the line to resume") from None
        why = check_record(rec, config)
        if why is not None:
            if torn:
                break
            raise GvdnError(f"{path} line {no} is not a trial record of this sweep: {why}")
        if torn:  # a whole record with only its newline missing
            good_end = len(data)
        key = (rec["mode"], rec["level"], rec["trial"])
        if key in out:
            raise GvdnError(f"{path} line {no}: trial {key[2]} of {key[0]} / {key[1]} is there twice")
        out[key] = rec
    if good_end < len(data) or (data and not data.endswith(b"\n")):
        with open_regular(path, what="trial log", follow_links=False, mode="r+b") as f:
            f.truncate(good_end)  # cut the torn line, end the last record, so appends start a fresh line
            if good_end and not data[:good_end].endswith(b"\n"):
                f.seek(0, os.SEEK_END)
                f.write(b"\n")
            f.flush()
            os.fsync(f.fileno())
    return out


class TrialLog:
    """``trials.jsonl``, appended one record per line, each flushed and fsynced as it finishes."""

    def __init__(self, path: Path) -> None:
        self.f = open_append(path)  # never through a link, never blocking on a FIFO

    def append(self, rec: dict[str, Any]) -> dict[str, Any]:
        """Write ``rec``; returns it as it reads back, so the table is the same fresh or resumed."""
        line = json.dumps(rec, allow_nan=False)
        self.f.write(line + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())
        return json.loads(line)

    def close(self) -> None:
        self.f.close()
