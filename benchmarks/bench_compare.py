"""Benchmark: the wall time of a ``whsim compare`` and where it goes (issue 14).

It runs the command as a user does (``python -m whsim.cli compare ...`` in a
subprocess, stderr piped so that the command prints one progress line per
finished (policy, day)), times each line as it arrives and prints:

* ``wall``: the whole command, start-up and report included;
* ``start``: until the first day finished (imports, policy set-up, pool
  start-up and that first day);
* ``days``: until the last day finished (the sweep);
* ``report``: from then to the end (tables and figures);
* ``day s``: the sum of the days' own seconds (``wall_seconds``), per policy
  and in all, and ``use``: that sum over ``days x jobs``, how busy the
  workers were (1.0: every core simulating all the time);
* a CPU probe (a fixed pure-Python loop) after the sweeps: on a shared virtual
  machine a core's speed varies by 2x at the same load average.

Each executor runs the same command with ``--executor`` (``default``: none
given, so the pool decides). Timings on a shared machine are noisy.

Run: ``python benchmarks/bench_compare.py [SCENARIO] [--policies P,Q] [--days N]
[--executors default,serial] [--jobs J]``. The default is the issue's
command: ``seed-replica --policies asnas,asnas-swap,hungarian,milp,ddqn --days 10``.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from whsim.sweep import default_jobs

DAY_LINE = re.compile(r"^\S+: (?P<label>.+) day \d+/\d+ done \([\d,]+ orders, (?P<s>[\d.]+) s\)")


def run_once(args: argparse.Namespace, executor: str, out: Path) -> dict:
    """Run the compare once; the times of its phases and of its days."""
    cmd = [sys.executable, "-m", "whsim.cli", "compare", args.scenario]
    cmd += ["--policies", args.policies, "--days", str(args.days), "--out", str(out)]
    if executor != "default":
        cmd += ["--executor", executor]
    if args.jobs is not None:
        cmd += ["--jobs", str(args.jobs)]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    start = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    first = last = None
    day_seconds: dict[str, float] = defaultdict(float)
    other: list[str] = []
    assert proc.stderr is not None
    for line in proc.stderr:
        m = DAY_LINE.match(line)
        if m is None:
            other.append(line.rstrip())
            continue
        last = time.perf_counter() - start
        first = last if first is None else first
        day_seconds[m["label"]] += float(m["s"])
    code = proc.wait()
    wall = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {code}:\n" + "\n".join(other))
    return {"wall": wall, "start": first, "days": last, "day_seconds": dict(day_seconds)}


def cpu_probe() -> float:
    """Seconds for a fixed pure-Python loop (10M additions): how fast this
    machine's core is right now. A shared virtual machine's core speed moves
    with its neighbours even at a low load average, so the figure is printed
    beside each sweep to read its wall time against."""
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default="seed-replica")
    parser.add_argument("--policies", default="asnas,asnas-swap,hungarian,milp,ddqn")
    parser.add_argument("--days", type=int, default=10)
    parser.add_argument("--executors", default="default")
    parser.add_argument("--jobs", type=int, default=None)
    args = parser.parse_args()
    jobs = args.jobs or default_jobs()
    print(
        f"python {platform.python_version()} on {platform.machine()}, {default_jobs()} cores "
        f"(load {os.getloadavg()[0]:.1f}); {args.scenario}: {args.policies}, {args.days} days"
    )
    print(
        f"{'executor':<9} {'wall s':>7} {'start s':>8} {'days s':>7} {'report s':>9} "
        f"{'day s':>7} {'use':>5}  day s per policy"
    )
    for executor in args.executors.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            r = run_once(args, executor, Path(tmp) / "compare")
        workers = 1 if executor == "serial" else jobs
        total = sum(r["day_seconds"].values())
        use = total / (r["days"] * workers) if r["days"] else float("nan")
        per = ", ".join(f"{k} {v:.1f}" for k, v in r["day_seconds"].items())
        print(
            f"{executor:<9} {r['wall']:>7.1f} {r['start']:>8.1f} {r['days']:>7.1f} "
            f"{r['wall'] - r['days']:>9.1f} {total:>7.1f} {use:>5.2f}  {per}"
        )
    print(f"cpu probe (10M-addition Python loop, after the sweeps): {cpu_probe():.2f} s")


if __name__ == "__main__":
    main()
