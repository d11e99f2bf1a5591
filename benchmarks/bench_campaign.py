"""Campaign scaling benchmark: the same 40-run campaign on 1 and on 2 Ray workers.

It writes a campaign of S2 with 20 seeds and the variants ``default`` and ``no_tube`` (40
runs, ``--duration`` simulated seconds each), runs it with ``nerfreach.campaigns.evaluate``
into a fresh folder per worker count (Ray embedded, as ``nerfreach evaluate`` does), and
prints the wall time of each (Ray's start included, and without it: first row to last),
the speed-up, and whether the two ``results.csv`` agree row for row on every column that
does not measure wall-clock time. The machine's load average is printed beside the timings:
other processes on the cores slow the parallel run more than the serial one.

Targets: speed-up >= 1.7 with 2 workers on a 2-core machine; identical rows (a correctness
target, counted in ``--quick`` runs too). Writes ``outputs/bench/campaign.json``.

Usage::

    .venv/bin/python benchmarks/bench_campaign.py                 # 40 runs, 1 and 2 workers
    .venv/bin/python benchmarks/bench_campaign.py --seeds 4 --duration 2   # a quick look
    .venv/bin/python benchmarks/bench_campaign.py --quick         # 2 runs of 1 s
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path

from _report import Target, write_results

from nerfreach.campaigns import evaluate
from nerfreach.campaigns.results import is_timing_column

SPEEDUP_TARGET = 1.7


def _load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def _table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    return [{key: value for key, value in row.items() if not is_timing_column(key)} for row in rows]


def _rows_span(out: Path) -> float:
    """Seconds from the first row's start to the last row's end (file times, run walls)."""
    starts, ends = [], []
    for path in (out / "runs").glob("*.json"):
        row = json.loads(path.read_text())
        end = path.stat().st_mtime
        ends.append(end)
        starts.append(end - float(row.get("run_wall_s") or 0.0))
    return max(ends) - min(starts) if ends else 0.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds of S2 (2 runs each)")
    parser.add_argument("--duration", type=float, default=6.0, help="simulated s per run")
    parser.add_argument("--workers", default="1,2", help="worker counts to compare")
    parser.add_argument(
        "--quick", action="store_true", help="1 seed (2 runs) of 1 s on 2 workers, one Ray start"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.duration, args.workers = 1, 1.0, "2"
    counts = [int(part) for part in args.workers.split(",")]

    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as work:
        work = Path(work)
        campaign = work / "bench.yaml"
        campaign.write_text(
            "name: bench\nscenarios: [s2]\n"
            f"seeds: [{', '.join(str(seed) for seed in range(args.seeds))}]\n"
            f"variants: [default, no_tube]\nduration_s: {args.duration}\n"
        )
        results = {}
        failures = 0
        print(
            f"cores: {os.cpu_count()}, campaign: {2 * args.seeds} runs of S2, "
            f"{args.duration:g} s each"
        )
        for count in counts:
            out = work / f"workers_{count}"
            before = _load_average()
            began = time.perf_counter()
            report = evaluate(campaign, out, workers=count, progress=False)
            wall = time.perf_counter() - began
            span = _rows_span(out)
            results[count] = (wall, span, _table(out / "results.csv"))
            failures += report.errors + report.crashed
            print(
                f"{count} worker(s): {wall:6.1f} s total, {span:6.1f} s first to last row, "
                f"{report.errors} errors, {report.crashed} crashed; load average before "
                f"{before}, after {_load_average()}"
            )
        base = counts[0]
        figures: dict = {
            "runs": 2 * args.seeds,
            "duration_s": args.duration,
            "wall_s": {str(count): results[count][0] for count in counts},
            "first_to_last_row_s": {str(count): results[count][1] for count in counts},
        }
        targets = [Target("runs with an error or a crash", failures, "==", 0, "", True)]
        for count in counts[1:]:
            speedup = results[base][0] / results[count][0]
            span_speedup = results[base][1] / results[count][1]
            same = results[base][2] == results[count][2]
            figures[f"speedup_{base}_to_{count}"] = speedup
            targets.append(
                Target(f"speed-up {base} -> {count} workers", speedup, ">=", SPEEDUP_TARGET)
            )
            targets.append(
                Target(f"rows identical, {base} and {count} workers", same, "==", True, "", True)
            )
            verdict = "meets" if speedup >= SPEEDUP_TARGET else "misses"
            print(
                f"speed-up {base} -> {count} workers: {speedup:.2f}x total, "
                f"{span_speedup:.2f}x first to last row ({verdict} the {SPEEDUP_TARGET}x "
                f"target); rows identical (non-timing columns): {same}"
            )
            if not same:
                for left, right in zip(results[base][2], results[count][2], strict=False):
                    if left != right:
                        diff = {k: (left[k], right.get(k)) for k in left if left[k] != right.get(k)}
                        print(f"  first differing row {left['run_id']}: {diff}")
                        break
    return write_results("campaign", figures, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
