"""Every benchmark under benchmarks/ runs in its ``--quick`` mode, writes its results file and
exits 0; the results file's exit rule and the generated page are checked on made-up figures.

A quick run reports every target but counts only the correctness ones (a collision, a wrong
answer), so a quick run that exits 0 says the benchmark works, not that it meets its
timings: ``make bench`` runs the full sizes, which count every target.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))

import _report  # noqa: E402
import report  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(path.name for path in BENCHMARKS.glob("bench_*.py")))
def test_benchmark_quick_mode_writes_its_results(script, tmp_path):
    name = Path(script).stem.removeprefix("bench_")
    env = {**os.environ, _report.OUT_VARIABLE: str(tmp_path / "bench")}
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--quick"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    record = json.loads((tmp_path / "bench" / f"{name}.json").read_text())
    assert record["benchmark"] == name and record["quick"] is True
    assert record["passed"] and record["exit_code"] == 0
    assert record["machine"]["cpu_count"] == os.cpu_count()
    assert record["load_average"]["end"] is not None
    assert record["targets"], "a benchmark states at least one target"
    assert any(target["correctness"] for target in record["targets"])
    for target in record["targets"]:
        assert target["counted"] == target["correctness"]
        if target["correctness"]:
            assert target["met"], target


def _targets(value: float) -> list[_report.Target]:
    return [
        _report.Target("tick", value, "<=", 2.0, "ms"),
        _report.Target("collisions", 0, "==", 0, correctness=True),
    ]


def test_a_missed_target_fails_a_full_run_and_is_only_reported_in_a_quick_one(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv(_report.OUT_VARIABLE, str(tmp_path))
    assert _report.write_results("made_up", {"tick_ms": 1.5}, _targets(1.5)) == 0
    assert _report.write_results("made_up", {"tick_ms": 3.0}, _targets(3.0)) == 1
    record = json.loads((tmp_path / "made_up.json").read_text())
    assert record["exit_code"] == 1 and not record["passed"]
    assert [t["met"] for t in record["targets"]] == [False, True]
    assert _report.write_results("made_up", {}, _targets(3.0), quick=True) == 0
    wrong = [_report.Target("collisions", 2, "==", 0, correctness=True)]
    assert _report.write_results("made_up", {}, wrong, quick=True) == 1
    assert "MISSED collisions" in capsys.readouterr().out


def test_a_target_without_a_value_or_with_nan_is_missed():
    assert not _report.Target("x", None, "<=", 1.0).met()
    assert not _report.Target("x", float("nan"), "<=", 1.0).met()
    assert _report.Target("x", 1.0, ">=", 1.0).met()


def test_report_generates_the_page_from_the_results_files(tmp_path, monkeypatch):
    monkeypatch.setenv(_report.OUT_VARIABLE, str(tmp_path / "bench"))
    _report.write_results("made_up", {"scene": {"tick_ms": [1.25, 3.5]}}, _targets(3.5))
    out = tmp_path / "benchmarks.md"
    assert report.main(["--out", str(out)]) == 0
    page = out.read_text()
    assert page.startswith("# Benchmarks")
    assert "| tick | 3.5 ms | <= 2 ms | **no** |" in page
    assert "| collisions (correctness) | 0 | == 0 | yes |" in page
    assert "| scene · tick_ms | 1.25, 3.5 |" in page
    assert "Not run: " in page and "`bench_mpc.py`" in page
