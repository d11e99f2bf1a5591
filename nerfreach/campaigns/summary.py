"""``summary.md`` of a campaign: per scene × mode × variant, then the baselines side by side.

Per group: runs, success (the goal reached, no collision), runs with a collision, the
minimum-clearance quantiles (min / p5 / p50 over runs), the tick-time quantiles (p50 / p99
over every tick of every run), the median time to goal (over the runs that reached it) and
fallbacks. Then: the ``no_tube`` ablation's collisions beside the default's, the ``cvxpy``
tick-time ratio against the default backend, and the ``gcs_open_loop`` collisions.
Failed runs (``error``/``crashed``) are counted and listed, never dropped silently.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nerfreach.campaigns.schema import Campaign
from nerfreach.io_utils import atomic_write_text

__all__ = ["GroupStats", "group_stats", "write_summary"]


class GroupStats:
    """The figures of one group of rows (all of the same scene, mode, scales and variant)."""

    def __init__(self, rows: Sequence[dict[str, Any]]) -> None:
        ok = [row for row in rows if row.get("status") == "ok"]
        metrics = [row["metrics"] for row in ok]
        self.runs = len(rows)
        self.finished = len(ok)
        self.failed = len(rows) - len(ok)
        self.reached = sum(bool(m.get("goal_reached")) for m in metrics)
        self.collided_runs = sum(_hits(m) > 0 for m in metrics)
        self.collisions = sum(_hits(m) for m in metrics)
        self.successes = sum(bool(m.get("goal_reached")) and _hits(m) == 0 for m in metrics)
        self.agent_collisions = sum(int(m.get("agent_collisions") or 0) for m in metrics)
        self.agent_collided_runs = sum(int(m.get("agent_collisions") or 0) > 0 for m in metrics)
        self.agent_runs = sum("agent_count" in m for m in metrics)
        clearances = [m["min_clearance_m"] for m in metrics if m.get("min_clearance_m") is not None]
        self.clearance = np.asarray(clearances, dtype=float)
        ticks = [value for row in ok for value in row.get("tick_ms") or []]
        self.ticks = np.asarray(ticks, dtype=float)
        times = [m["time_to_goal_s"] for m in metrics if m.get("time_to_goal_s") is not None]
        self.time_to_goal = np.asarray(times, dtype=float)
        self.fallbacks = sum(int(m.get("fallbacks", 0)) for m in metrics)

    @property
    def success_rate(self) -> float | None:
        """Successes over all runs of the group (failed runs count as failures)."""
        return self.successes / self.runs if self.runs else None

    def tick_quantile(self, q: float) -> float | None:
        return float(np.quantile(self.ticks, q)) if self.ticks.size else None

    def clearance_quantile(self, q: float) -> float | None:
        return float(np.quantile(self.clearance, q)) if self.clearance.size else None


def _hits(metrics: dict[str, Any]) -> int:
    """Collisions of a run: with the static obstacles and with the agents."""
    return int(metrics.get("collisions", 0)) + int(metrics.get("agent_collisions") or 0)


def group_key(row: dict[str, Any]) -> tuple:
    """(scenario, mode, W scale, E0 scale, variant) of a row; a run whose agents' controller
    the campaign set has the variant labelled ``"variant, <controller> agents"``."""
    variant = row["variant"]
    if row.get("agent_controller"):
        variant = f"{variant}, {row['agent_controller']} agents"
    return (
        row["scenario"],
        row["mode"],
        float(row["actuation_error_scale"]),
        float(row["estimation_error_scale"]),
        variant,
    )


def group_stats(rows: Sequence[dict[str, Any]]) -> dict[tuple, GroupStats]:
    """:class:`GroupStats` per :func:`group_key`, in first-seen order."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[group_key(row)].append(row)
    return {key: GroupStats(items) for key, items in groups.items()}


def _number(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}g}"


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.0f} %"


def _label(key: tuple, scales: bool) -> list[str]:
    scenario, mode, w_scale, e_scale, variant = key
    cells = [scenario, mode]
    if scales:
        cells += [f"{w_scale:g}", f"{e_scale:g}"]
    return [*cells, variant]


def write_summary(
    out_dir: Path, campaign: Campaign, rows: Sequence[dict[str, Any]], total: int | None = None
) -> Path:
    """Writes ``DIR/summary.md`` (atomically) from the rows (in campaign order)."""
    stats = group_stats(rows)
    scales = len({(k[2], k[3]) for k in stats}) > 1
    lines = [f"# Campaign {campaign.name}", ""]
    done = len(rows)
    failed = sum(row.get("status") != "ok" for row in rows)
    lines.append(
        f"{done} of {total if total is not None else done} runs have rows; {failed} failed "
        "(error or crashed). Success: the goal reached with no collision (failed runs count "
        "as failures). Clearance: the minimum over each run, quantiles over runs. Tick: the "
        "MPC solve time of every tick of every run (ms). Time to goal: median over the runs "
        "that reached it."
    )
    lines.append("")
    header = ["scene", "mode", *(["W×", "E0×"] if scales else []), "variant"]
    header += [
        "runs",
        "success",
        "collided runs",
        "collisions",
        "clearance min / p5 / p50 (m)",
        "tick p50 / p99 (ms)",
        "time to goal (s)",
        "fallbacks",
    ]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    for key, group in stats.items():
        cells = _label(key, scales)
        cells += [
            f"{group.runs}" + (f" ({group.failed} failed)" if group.failed else ""),
            _percent(group.success_rate),
            f"{group.collided_runs}",
            f"{group.collisions}",
            " / ".join(_number(group.clearance_quantile(q)) for q in (0.0, 0.05, 0.5)),
            " / ".join(_number(group.tick_quantile(q)) for q in (0.5, 0.99)),
            _number(float(np.median(group.time_to_goal)) if group.time_to_goal.size else None),
            f"{group.fallbacks}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines += _baselines(stats)
    lines += _agents(stats)
    failures = [row for row in rows if row.get("status") != "ok"]
    if failures:
        lines += ["## Failed runs", ""]
        for row in failures[:50]:
            lines.append(f"- `{row['run_id']}`: {row.get('status')}: {row.get('error', '')}")
        if len(failures) > 50:
            lines.append(f"- … and {len(failures) - 50} more (see results.csv)")
        lines.append("")
    return atomic_write_text(Path(out_dir) / "summary.md", "\n".join(lines))


def _baselines(stats: dict[tuple, GroupStats]) -> list[str]:
    """The ablation and baseline sections, comparing each variant with ``default``."""
    lines: list[str] = []
    pairs = {
        variant: [
            (key, stats[(*key[:4], "default")], group)
            for key, group in stats.items()
            if key[4] == variant and (*key[:4], "default") in stats
        ]
        for variant in ("no_tube", "cvxpy", "gcs_open_loop")
    }
    if pairs["no_tube"]:
        lines += [
            "## Ablation: no reachable-set tube (`no_tube`)",
            "",
            "The same MPC with E(t) ≡ {0}, no chord margin and no tightening beyond 10 µm, "
            "simulated with the real W and E0. Collisions are counted by the independent "
            "clearance check of the executed trajectory.",
            "",
            "| scene | mode | default: collided runs / runs | no_tube: collided runs / runs "
            "| no_tube collisions | no_tube clearance min (m) | success default / no_tube |",
            "|---|---|---|---|---|---|---|",
        ]
        for key, base, group in pairs["no_tube"]:
            lines.append(
                f"| {key[0]} | {key[1]} | {base.collided_runs} / {base.runs} | "
                f"{group.collided_runs} / {group.runs} | {group.collisions} | "
                f"{_number(group.clearance_quantile(0.0))} | {_percent(base.success_rate)} / "
                f"{_percent(group.success_rate)} |"
            )
        lines.append("")
    if pairs["cvxpy"]:
        lines += [
            "## Baseline: the same QP in CVXPY (`cvxpy`)",
            "",
            "Tick time of the CVXPY backend (a fresh cvxpy.Problem each tick, OSQP) over the "
            "default backend (persistent OSQP workspace, warm-started); ratio of medians and "
            "of 99th percentiles over every tick.",
            "",
            "| scene | mode | default p50 (ms) | cvxpy p50 (ms) | ratio p50 | ratio p99 |",
            "|---|---|---|---|---|---|",
        ]
        for key, base, group in pairs["cvxpy"]:
            ratio50 = _ratio(group.tick_quantile(0.5), base.tick_quantile(0.5))
            ratio99 = _ratio(group.tick_quantile(0.99), base.tick_quantile(0.99))
            lines.append(
                f"| {key[0]} | {key[1]} | {_number(base.tick_quantile(0.5))} | "
                f"{_number(group.tick_quantile(0.5))} | {_number(ratio50)}× | "
                f"{_number(ratio99)}× |"
            )
        lines.append("")
    if pairs["gcs_open_loop"]:
        lines += [
            "## Baseline: GCS path tracked open loop (`gcs_open_loop`)",
            "",
            "A GcsTrajectoryOptimization path through Iris regions of the free C-space, timed "
            "rest to rest within U ⊖ W and v_max and played open loop under the real W.",
            "",
            "| scene | mode | default: collided runs / runs | open loop: collided runs / runs "
            "| open loop collisions | success default / open loop |",
            "|---|---|---|---|---|---|",
        ]
        for key, base, group in pairs["gcs_open_loop"]:
            lines.append(
                f"| {key[0]} | {key[1]} | {base.collided_runs} / {base.runs} | "
                f"{group.collided_runs} / {group.runs} | {group.collisions} | "
                f"{_percent(base.success_rate)} / {_percent(group.success_rate)} |"
            )
        lines.append("")
    return lines


def _agents(stats: dict[tuple, GroupStats]) -> list[str]:
    """Agent scenes: collisions with the agents per variant and agent controller."""
    rows = [(key, group) for key, group in stats.items() if group.agent_runs]
    if not rows:
        return []
    lines = [
        "## Agents",
        "",
        "Collisions with the moving agents (the certified check of the two continuous "
        "motions), per planner variant and agent controller. `constant_velocity` predicts "
        "each agent at its measured velocity (common practice, no guarantee).",
        "",
        "| scene | mode | variant | runs | agent collisions | runs with one | goal reached |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, group in rows:
        lines.append(
            f"| {key[0]} | {key[1]} | {key[4]} | {group.runs} | {group.agent_collisions} | "
            f"{group.agent_collided_runs} | {_percent(group.reached / group.runs)} |"
        )
    lines.append("")
    return lines


def _ratio(numerator: float | None, denominator: float | None) -> float | None:
    if numerator is None or not denominator:
        return None
    return numerator / denominator
