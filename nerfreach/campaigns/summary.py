"""``summary.md`` of a campaign: per scene × mode × errors × variant, then the baselines.

Per group: runs, success (the goal reached, no collision), runs with a collision, the
minimum-clearance quantiles (min / p5 / p50 over runs), the tick-time quantiles (p50 / p99
over every tick of every run), the median time to goal (over the runs that reached it) and
fallbacks. Then the ablation table: collided runs of every variant side by side, per scene
and simulated errors (model and scale), each row marked as within the design bounds (the
errors the planner was built for, where the tube's guarantee applies) or a stress test;
then the ``cvxpy`` tick-time ratio against the default backend, and the ``gcs_open_loop``
collisions. Failed runs (``error``/``crashed``) are counted and listed, never dropped
silently.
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
        self.max_penetration = max(
            (float(m.get("max_penetration_m") or 0.0) for m in metrics), default=0.0
        )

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
    """(scenario, mode, W scale, E0 scale, error model, error scale, variant) of a row.

    Rows from before the error model count as random at scale 1. A run whose agents'
    controller the campaign set has the variant labelled ``"variant, <controller> agents"``.
    """
    variant = row["variant"]
    if row.get("agent_controller"):
        variant = f"{variant}, {row['agent_controller']} agents"
    return (
        row["scenario"],
        row["mode"],
        float(row["actuation_error_scale"]),
        float(row["estimation_error_scale"]),
        str(row.get("errors") or "random"),
        float(row.get("error_scale") or 1.0),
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


def _label(key: tuple, scales: bool, errors: bool, variant: bool = True) -> list[str]:
    scenario, mode, w_scale, e_scale, model, error_scale, name = key
    cells = [scenario, mode]
    if scales:
        cells += [f"{w_scale:g}", f"{e_scale:g}"]
    if errors:
        cells += [model, f"{error_scale:g}"]
    return [*cells, name] if variant else cells


def write_summary(
    out_dir: Path, campaign: Campaign, rows: Sequence[dict[str, Any]], total: int | None = None
) -> Path:
    """Writes ``DIR/summary.md`` (atomically) from the rows (in campaign order)."""
    stats = group_stats(rows)
    scales = len({(k[2], k[3]) for k in stats}) > 1
    errors = len({(k[4], k[5]) for k in stats}) > 1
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
    header = ["scene", "mode", *(["W×", "E0×"] if scales else [])]
    header += [*(["errors", "error×"] if errors else []), "variant"]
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
        cells = _label(key, scales, errors)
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
    lines += _ablation(stats, scales)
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
            (key, stats[(*key[:-1], "default")], group)
            for key, group in stats.items()
            if key[-1] == variant and (*key[:-1], "default") in stats
        ]
        for variant in ("cvxpy", "gcs_open_loop")
    }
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


ABLATION_TEXT = (
    "`no_tube` is the same MPC with E(t) ≡ {0}, no chord margin and no tightening beyond "
    "10 µm. Every variant is simulated with the row's errors: `random` (seeded, uniform in "
    "the boxes) or `adversarial` (each tick the corner of W that pushes toward the nearest "
    "obstacle and the corner of E0 that hides the approach), at error× times the W and E0 "
    "the planners were built for. Rows at 1× are within the design bounds: the default's "
    "reachable-set tube covers every such error, and its guarantee is 0 collisions. Rows "
    "above 1× are stress tests outside those bounds, where no variant is guaranteed "
    "anything. A cell is collided runs / runs, then the deepest penetration of the body "
    "into an obstacle at the dense samples of the check (none shown: a touch, or a contact "
    "between samples). Collisions are counted by the independent clearance check of the "
    "executed trajectory."
)
"""The explanation above the ablation table."""


def _bounds(error_scale: float) -> str:
    return "design (guarantee)" if error_scale <= 1.0 else "stress test"


def _depth(penetration: float) -> str:
    """`` (x.x mm)`` for a positive penetration depth (m), else nothing (a touch)."""
    return f" ({1000 * penetration:.1f} mm)" if penetration > 0.0 else ""


def _cell(group: GroupStats | None) -> str:
    if group is None:
        return "–"
    return f"{group.collided_runs} / {group.runs}" + _depth(group.max_penetration)


def _ablation(stats: dict[tuple, GroupStats], scales: bool) -> list[str]:
    """The ablation table: collided runs per variant, by scene and simulated errors, beside
    ``default`` (only when the campaign runs ``no_tube``)."""
    if not any(key[-1] == "no_tube" for key in stats):
        return []
    order = ("default", "no_tube", "cvxpy", "gcs_open_loop")
    variants = [name for name in order if any(key[-1] == name for key in stats)]
    conditions = list(dict.fromkeys(key[:-1] for key in stats if key[-1] == "no_tube"))
    lines = ["## Ablation: collisions per variant under random and adversarial errors", ""]
    lines += [ABLATION_TEXT, ""]
    # The totals per error model and scale, over every scene.
    totals: dict[tuple, dict[str, list[GroupStats]]] = defaultdict(lambda: defaultdict(list))
    for condition in conditions:
        for name in variants:
            if (*condition, name) in stats:
                totals[condition[4:6]][name].append(stats[(*condition, name)])
    lines += ["| errors | error× | bounds | " + " | ".join(variants) + " |"]
    lines += ["|" + "---|" * (3 + len(variants))]
    models = {"random": 0, "adversarial": 1}
    ordered = sorted(totals.items(), key=lambda item: (models.get(item[0][0], 2), item[0]))
    for (model, error_scale), groups in ordered:
        cells = [model, f"{error_scale:g}", _bounds(error_scale)]
        for name in variants:
            items = groups.get(name, [])
            runs = sum(group.runs for group in items)
            collided = sum(group.collided_runs for group in items)
            deepest = max((group.max_penetration for group in items), default=0.0)
            cell = f"{collided} / {runs}" if items else "–"
            cells.append(cell + _depth(deepest))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    header = ["scene", "mode", *(["W×", "E0×"] if scales else []), "errors", "error×", "bounds"]
    lines += ["| " + " | ".join([*header, *variants]) + " |"]
    lines += ["|" + "---|" * (len(header) + len(variants))]
    for condition in conditions:
        cells = _label((*condition, ""), scales, True, variant=False)
        cells.append(_bounds(condition[5]))
        cells += [_cell(stats.get((*condition, name))) for name in variants]
        lines.append("| " + " | ".join(cells) + " |")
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
            f"| {key[0]} | {key[1]} | {key[-1]} | {group.runs} | {group.agent_collisions} | "
            f"{group.agent_collided_runs} | {_percent(group.reached / group.runs)} |"
        )
    lines.append("")
    return lines


def _ratio(numerator: float | None, denominator: float | None) -> float | None:
    if numerator is None or not denominator:
        return None
    return numerator / denominator
