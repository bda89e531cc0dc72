r"""Benchmark of the command's start-up: whole-process wall time against numpy and pandas alone.

What is measured
----------------
Each command below is run as a fresh process (:func:`subprocess.run`, output discarded, from a
temporary working directory), and its wall time taken with :func:`time.perf_counter` around the
run: interpreter start, imports, the work and exit, as a user waits for it.

- *baseline*: ``python -c "import numpy, pandas"``, the floor every command stands on (the
  screen's tables are pandas frames);
- ``advisor --help``;
- ``advisor screen``: the packaged default case (ieee39);
- ``advisor screen fleet``: the packaged fleet case;
- ``python -c "import advisor"``, for reference.

The commands take turns: each round runs every command once, in the same order, after one
warm-up round (so that every file is in the page cache). The figure per command is the median
over ``--repeats`` rounds (default 15); its difference against the baseline's median is the
start-up cost of the command beyond numpy and pandas. The goal (issue 13, item 7) is at most
``--goal`` (default 0.6 s) for ``advisor --help`` and ``advisor screen``. The machine is shared,
so each round's own difference (the command minus the baseline of the same round) is recorded
too, with its median, and the CPU time (user + system) of each process, which another process's
load disturbs less than the wall time.

Bytecode is cached as after an install: the commands run with ``PYTHONPYCACHEPREFIX`` in a
temporary directory (filled by the warm-up round; nothing is written into the source tree) and
without ``PYTHONDONTWRITEBYTECODE``, which would otherwise make a source checkout compile each of
its modules at every start (``--no-bytecode-cache`` measures that instead).

A command that exits non-zero fails the benchmark (``RuntimeError``) before anything is written.

How to run
----------
From the repository root, with the package installed (the ``advisor`` console script beside
this Python, or on ``PATH``)::

    python benchmarks/bench_startup.py
    python benchmarks/bench_startup.py --repeats 5 --out /tmp/startup.json

Options: ``--repeats`` (default 15), ``--goal`` (default 0.6 s), ``--no-bytecode-cache``,
``--out`` (default ``benchmarks/results/startup.json``). The JSON holds the machine facts, the
settings, and per command its argument list, every round's wall and CPU time, the medians, the
differences against the baseline and whether the goal is met. A table is printed.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine_facts

import advisor

RESULTS = Path(__file__).resolve().parent / "results" / "startup.json"
BASELINE = "baseline"
#: Commands held to the goal.
HELD = ("advisor --help", "advisor screen")


def advisor_exe() -> str:
    """The ``advisor`` console script beside this Python, else on ``PATH``."""
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("advisor", path=search)
    if exe is None:
        raise RuntimeError("the advisor console script is not installed")
    return exe


def commands() -> dict[str, list[str]]:
    """Name -> argument list of every command timed."""
    exe = advisor_exe()
    return {
        BASELINE: [sys.executable, "-c", "import numpy, pandas"],
        "advisor --help": [exe, "--help"],
        "advisor screen": [exe, "screen"],
        "advisor screen fleet": [exe, "screen", "fleet"],
        "import advisor": [sys.executable, "-c", "import advisor"],
    }


def child_env(cache_dir: str | None) -> dict[str, str]:
    """The commands' environment: bytecode cached under ``cache_dir`` (None: as given)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = cache_dir
    return env


def run_once(argv: list[str], cwd: str, env: dict[str, str]) -> tuple[float, float]:
    """Wall time [s] and CPU time (user + system) [s] of one run of ``argv``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(
        argv, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{argv} exited {proc.returncode}: {proc.stderr.decode()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def measure(repeats: int, cache: bool) -> dict[str, dict[str, Any]]:
    """Every command's wall and CPU time over ``repeats`` rounds, after one warm-up round."""
    cmds = commands()
    walls: dict[str, list[float]] = {name: [] for name in cmds}
    cpus: dict[str, list[float]] = {name: [] for name in cmds}
    with tempfile.TemporaryDirectory() as cwd:
        env = child_env(str(Path(cwd) / "pycache") if cache else None)
        for argv in cmds.values():
            run_once(argv, cwd, env)
        for _ in range(repeats):
            for name, argv in cmds.items():
                wall, cpu = run_once(argv, cwd, env)
                walls[name].append(wall)
                cpus[name].append(cpu)
    return {name: {"argv": cmds[name], "wall_s": walls[name], "cpu_s": cpus[name]} for name in cmds}


def summarise(runs: dict[str, dict[str, Any]], goal_s: float) -> dict[str, dict[str, Any]]:
    """Medians, differences against the baseline and the goal, per command."""
    base = runs[BASELINE]
    base_wall = statistics.median(base["wall_s"])
    base_cpu = statistics.median(base["cpu_s"])
    out = {}
    for name, r in runs.items():
        wall = statistics.median(r["wall_s"])
        paired = [w - b for w, b in zip(r["wall_s"], base["wall_s"], strict=True)]
        row = {
            **r,
            "median_wall_s": wall,
            "min_wall_s": min(r["wall_s"]),
            "median_cpu_s": statistics.median(r["cpu_s"]),
            "over_baseline_s": wall - base_wall,
            "over_baseline_paired_median_s": statistics.median(paired),
            "cpu_over_baseline_s": statistics.median(r["cpu_s"]) - base_cpu,
        }
        if name in HELD:
            row["goal_s"] = goal_s
            row["within_goal"] = bool(row["over_baseline_s"] <= goal_s)
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--goal", type=float, default=0.6, help="seconds over the baseline")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--no-bytecode-cache",
        action="store_true",
        help="run in this environment as it is (PYTHONDONTWRITEBYTECODE compiles every module "
        "of a source tree at every start)",
    )
    args = parser.parse_args(argv)
    facts = machine_facts()
    runs = measure(args.repeats, cache=not args.no_bytecode_cache)
    rows = summarise(runs, args.goal)
    data = {
        "benchmark": "bench_startup",
        "timestamp_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(["bench_startup.py", *(argv if argv is not None else sys.argv[1:])]),
        "machine": {**facts, "load_average_at_end": list(os.getloadavg())},
        "advisor_file": advisor.__file__,
        "settings": {
            "repeats": args.repeats,
            "goal_s": args.goal,
            "statistic": "median",
            "bytecode_cache": not args.no_bytecode_cache,
        },
        "commands": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    print(f"{'command':<22} {'median s':>9} {'min s':>7} {'over base s':>12} "
          f"{'paired s':>9} {'cpu s':>7}  goal")  # fmt: skip
    for name, r in rows.items():
        goal = "" if "within_goal" not in r else ("met" if r["within_goal"] else "MISSED")
        print(
            f"{name:<22} {r['median_wall_s']:9.3f} {r['min_wall_s']:7.3f} "
            f"{r['over_baseline_s']:12.3f} {r['over_baseline_paired_median_s']:9.3f} "
            f"{r['median_cpu_s']:7.3f}  {goal}"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
