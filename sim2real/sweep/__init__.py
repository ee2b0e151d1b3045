"""Monte Carlo sweep of the physics rollout: execution modes x disturbance levels, many trials each.

A cell is one (execution mode, disturbance level). Trial t of every cell uses seed ``seed + t``,
so every mode meets the same disturbance draws (common random numbers) and the modes are
compared on equal luck. A trial depends on its seed alone, so the table is the same for any
number of workers. Each finished trial is appended to ``trials.jsonl`` (fsync per line), which is
also the resume state: an interrupted sweep keeps what finished, and ``--resume`` runs the rest.

``backend="ray"`` runs chunks of trials as Ray tasks (``gvdn.backend``) instead of worker
processes: each task gets the policy and layout files' bytes, sends every trial record (and a
worst-trial recording's bytes) back as it finishes, and this process writes them as before.

Outputs in the sweep folder: ``config.json`` (exact config and provenance, written first),
``trials.jsonl``, ``sweep.json``, ``sweep.csv``, ``sweep.md``, ``sweep.png`` and, unless recording
is off, ``worst-<mode>-<level>.rrd``: the worst trial of each cell re-run with a ``Recorder``.

The package's modules, one role each: ``config`` (modes, levels, the ``SweepConfig``), ``trials`` (a trial in a
worker, and the runner over processes or Ray), ``log`` (the trials file and resume), ``stats`` (rates,
intervals, percentiles, the worst trial), ``tables`` (markdown, CSV, plot) and ``run`` (the folder and the
whole sweep).
"""

from sim2real.sweep.config import (
    MAX_TRIALS,
    TIMING_KEYS,
    TRIALS_FILE,
    Level,
    Mode,
    SweepConfig,
    parse_level,
    parse_mode,
    split_list,
)
from sim2real.sweep.log import TrialLog, read_trials
from sim2real.sweep.run import run_sweep
from sim2real.sweep.stats import cell_stats, smallest_safe_period, wilson_interval
from sim2real.sweep.tables import markdown, safe_period_line
from sim2real.sweep.trials import run_trial

__all__ = ["MAX_TRIALS", "TIMING_KEYS", "TRIALS_FILE", "Level", "Mode", "SweepConfig", "TrialLog", "cell_stats",
           "markdown", "parse_level", "parse_mode", "read_trials", "run_sweep", "run_trial", "safe_period_line",
           "smallest_safe_period", "split_list", "wilson_interval"]
