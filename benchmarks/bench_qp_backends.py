"""The MPC's QPs, recorded from closed-loop runs, replayed side by side through each backend.

Recording: the packaged scenes S2 (mode "facets") and clutter1000 (mode "corridor") run in
closed loop as in ``bench_mpc.py`` (``scene_run``), with ``MpcProgram._solve`` and
``OsqpWorkspace.solve`` wrapped (at run time; the planning code is unchanged) so that every
QP the MPC hands OSQP is kept: the stacked uncondensed data, the warm start, the OSQP
settings of that solve, and the program's centre, goal centre and target. Refinement solves
are left out (an exact answer makes them unnecessary); each kept record is one first solve
of a row set.

Replay, per record and in turn for every backend (so that all see the same load):

* ``today``: the uncondensed QP (192 variables) on one persistent OSQP workspace, updated in
  place and warm-started exactly as the MPC did (today's backend);
* the condensed QP (``nerfreach.planning.qp.condensed``, 66 variables) through DAQP, PIQP,
  OSQP (today's tolerances), Drake's Clarabel and the fair CVXPY baseline (built once, DPP)
  on OSQP and on DAQP; each warm-started from the inputs of the MPC's guess.

Figures per backend: median / p95 / p99 of the solve time (the call into the solver; for
the condensed backends also with the per-tick condensation), the largest constraint
violation of the exact rollout of the answer's inputs (the plan check's view), the largest
cost above the best answer's, and the ratios to ``today`` measured in the same run (both
ways). Each record is replayed ``--repeats`` times (whole sequences, fresh solvers per pass)
and the fastest pass per record is kept. Exits 1 when the ``--default`` backend's median
(condensation included) is above today's.

Run: ``nice -n 10 python benchmarks/bench_qp_backends.py`` (shared CPU: read the ratios).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from nerfreach.planning.qp import (
    CondensedCost,
    CondensedMpcQp,
    PositionRows,
    QpStatus,
    make_backend,
)
from nerfreach.planning.qp import osqp_workspace as workspace_module
from nerfreach.planning.qp import program as program_module


@dataclass
class Record:
    """One QP the MPC solved (centred coordinates), as recorded."""

    scene: str
    program: int
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    lower: np.ndarray
    upper: np.ndarray
    constant: float
    primal: np.ndarray
    duals: np.ndarray | None
    overrides: dict
    reset_rho: bool
    options: dict
    context: dict = field(default_factory=dict)


def record_scene(name: str, ticks: int, seed: int) -> list[Record]:
    """Runs ``bench_mpc.scene_run(name)`` with the recording wrappers in place."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_mpc import scene_run

    records: list[Record] = []
    current: dict[str, Any] = {}
    alive: list[Any] = []  # the workspaces, so that their ids stay unique
    original_solve = program_module.MpcProgram._solve
    original_workspace_solve = workspace_module.OsqpWorkspace.solve

    def program_solve(self, guess, duals, refine, final=True):
        current["program"] = self if refine is None else None
        return original_solve(self, guess, duals, refine, final)

    def workspace_solve(self, primal, duals, overrides=None, *, reset_rho=False):
        program = current.get("program")
        if program is not None and primal is not None:
            current["program"] = None
            alive.append(self)
            records.append(_record(name, program, self, primal, duals, overrides, reset_rho))
        return original_workspace_solve(self, primal, duals, overrides, reset_rho=reset_rho)

    program_module.MpcProgram._solve = program_solve
    workspace_module.OsqpWorkspace.solve = workspace_solve
    try:
        scene_run(name, ticks, seed, "program")  # the program records its QPs
    finally:
        program_module.MpcProgram._solve = original_solve
        workspace_module.OsqpWorkspace.solve = original_workspace_solve
    return records


def _record(scene, program, workspace, primal, duals, overrides, reset_rho) -> Record:
    """The record of one solve: the workspace's data (as OSQP is about to see it) and the
    program's centre, goal centre and target (private fields, read only here)."""
    settings = program._settings
    center = np.asarray(program._center, dtype=float)
    target = None if program._target is None else np.asarray(program._target) - center
    context = {
        "settings": settings,
        "slices": dict(workspace.block_slices),
        "variables": {name: program.variable_indices(name) for name in "pvuye"},
        "goal_center": np.asarray(program._goal_center, dtype=float) - center,
        "target": target,
    }
    return Record(
        scene=scene,
        program=id(workspace),
        P=workspace.P(),
        q=workspace.q(),
        A=workspace.A(),
        lower=workspace.lower.copy(),
        upper=workspace.upper.copy(),
        constant=workspace.cost_constant,
        primal=np.array(primal, dtype=float),
        duals=None if duals is None else np.array(duals, dtype=float),
        overrides=dict(overrides or {}),
        reset_rho=bool(reset_rho),
        options=dict(workspace._options),
        context=context,
    )


class Condenser:
    """The condensed QP of a record: one ``CondensedMpcQp`` per program, rows read from the
    stacked data (arena and separation blocks, restricted to the positions)."""

    def __init__(self) -> None:
        self._models: dict[int, CondensedMpcQp] = {}

    def model(self, record: Record) -> CondensedMpcQp:
        if record.program not in self._models:
            c = record.context
            s, slices, variables = c["settings"], c["slices"], c["variables"]
            A = record.A.tocsr()
            goal = A[slices["goal"]][:, variables["y"]].toarray()
            error = A[slices["terminal_error"]][:, variables["e"]].toarray()
            cost = CondensedCost(
                s.goal_weight,
                s.running_goal_weight,
                s.input_weight,
                s.velocity_weight,
                s.regularization_weight,
            )
            input_bound = float(record.upper[slices["inputs"]][0])
            speed_bound = float(record.upper[slices["speeds"]][0])
            support = record.upper[slices["terminal_error"]]
            self._models[record.program] = CondensedMpcQp(
                s.horizon, s.time_step, cost, input_bound, speed_bound, goal, (error, support)
            )
        return self._models[record.program]

    def rows(self, record: Record) -> PositionRows:
        """The record's position rows (zero rows, the inactive padding, left out)."""
        c = record.context
        N = c["settings"].horizon
        A = record.A.tocsr()
        blocks = [c["slices"][name] for name in ("arena", "separation") if name in c["slices"]]
        if not blocks:
            return PositionRows.empty()
        index = np.concatenate([np.arange(b.start, b.stop) for b in blocks])
        dense = A[index][:, c["variables"]["p"]].toarray().reshape(len(index), N + 1, 3)
        size = np.abs(dense).sum(axis=2)
        active = size.max(axis=1) > 0
        step = np.argmax(size, axis=1)
        normal = dense[np.arange(len(index)), step]
        keep = np.flatnonzero(active)
        return PositionRows(
            step[keep], normal[keep], record.lower[index][keep], record.upper[index][keep]
        )

    def qp(self, record: Record):
        model = self.model(record)
        c = record.context
        x0 = record.lower[c["slices"]["initial"]]
        goal_upper = record.upper[c["slices"]["goal"]]
        return model, x0, model.qp(x0, self.rows(record), goal_upper, c["goal_center"], c["target"])

    def lift(self, record: Record, model: CondensedMpcQp, x0: np.ndarray, z: np.ndarray):
        """The stacked decision vector of a condensed solution."""
        p, v, u, y, e = model.trajectory(x0, z)
        x = np.zeros(record.A.shape[1])
        variables = record.context["variables"]
        for name, value in zip("pvuye", (p, v, u, y, e), strict=True):
            x[variables[name]] = np.ravel(value)
        return x

    def condensed_point(self, record: Record, model: CondensedMpcQp, x: np.ndarray):
        """z = [U; y; e] of a stacked solution (its inputs, to be rolled out exactly)."""
        variables = record.context["variables"]
        return np.concatenate([x[variables["u"]], x[variables["y"]], x[variables["e"]]])


class TodayReplay:
    """Today's backend: one persistent OSQP workspace per program, fed as the MPC fed it."""

    def __init__(self) -> None:
        import osqp

        self._osqp = osqp
        self._solvers: dict[int, Any] = {}
        self._last: dict[int, Record] = {}
        self._rho_adapted: dict[int, bool] = {}

    def solve(self, record: Record) -> tuple[np.ndarray | None, float, bool]:
        osqp = self._osqp
        began = time.perf_counter()
        solver = self._solvers.get(record.program)
        options = record.options
        if solver is None:
            solver = osqp.OSQP()
            solver.setup(record.P, record.q, record.A, record.lower, record.upper, **options)
            self._solvers[record.program] = solver
            self._rho_adapted[record.program] = False
        else:
            last = self._last[record.program]
            if record.reset_rho and self._rho_adapted[record.program]:
                solver.update_settings(rho=float(options.get("rho", 0.1)))
                self._rho_adapted[record.program] = False
            if not np.array_equal(last.A.data, record.A.data):
                solver.update(Ax=record.A.data)
            solver.update(l=record.lower, u=record.upper)
            if not np.array_equal(last.P.data, record.P.data):
                solver.update(Px=record.P.data)
            if not np.array_equal(last.q, record.q):
                solver.update(q=record.q)
        duals = np.zeros(len(record.lower)) if record.duals is None else record.duals
        solver.warm_start(x=record.primal, y=duals)
        if record.overrides:
            solver.update_settings(**record.overrides)
        result = solver.solve(raise_error=False)
        if record.overrides:
            solver.update_settings(**{name: options[name] for name in record.overrides})
        seconds = time.perf_counter() - began
        self._last[record.program] = record
        self._rho_adapted[record.program] |= int(result.info.rho_updates) > 0
        status = osqp.SolverStatus(result.info.status_val)
        ok = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        answer = (
            np.array(result.x) if ok or status == osqp.SolverStatus.OSQP_MAX_ITER_REACHED else None
        )
        infeasible = "INFEASIBLE" in status.name
        return answer, seconds, ok, infeasible


def condensed_backends(names: list[str], tolerance: float, iterations: int) -> dict[str, Any]:
    """The condensed backends to replay (OSQP at today's tolerance, without polishing)."""
    backends = {}
    for name in names:
        if name == "osqp":
            backends[name] = make_backend(
                "osqp", eps_abs=tolerance, eps_rel=tolerance, max_iter=iterations, polishing=False
            )
        elif name.startswith("cvxpy-"):
            solver = name.split("-", 1)[1].upper()
            options = {"eps_abs": tolerance, "eps_rel": tolerance} if solver == "OSQP" else {}
            backends[name] = make_backend("cvxpy", solver=solver, **options)
        else:
            backends[name] = make_backend(name)
    return backends


def replay(records: list[Record], names: list[str], repeats: int) -> dict[str, dict]:
    """Per backend: fastest-pass times, condensation times, violations and costs per record."""
    condenser = Condenser()
    prepared = [condenser.qp(record) for record in records]
    condense_seconds = np.full(len(records), np.inf)  # CPU time of the per-tick condensation
    for _ in range(repeats):
        for i, record in enumerate(records):
            model, x0, _ = prepared[i]
            rows = condenser.rows(record)
            c = record.context
            goal_upper = record.upper[c["slices"]["goal"]]
            began = time.thread_time()
            model.qp(x0, rows, goal_upper, c["goal_center"], c["target"])
            condense_seconds[i] = min(condense_seconds[i], time.thread_time() - began)
    first = records[0].context["settings"]
    figures: dict[str, dict] = {
        name: {
            "seconds": np.full(len(records), np.inf),
            "cpu": np.full(len(records), np.inf),
            "violation": np.full(len(records), np.nan),
            "cost": np.full(len(records), np.nan),
            "failed": np.zeros(len(records), dtype=bool),
            "infeasible": np.zeros(len(records), dtype=bool),
        }
        for name in ["today", *names]
    }
    for _ in range(repeats):
        today = TodayReplay()
        backends = condensed_backends(names, first.solver_tolerance, first.max_iterations)
        for i, record in enumerate(records):
            model, x0, qp = prepared[i]
            bounds = (qp.variable_lower, qp.variable_upper)
            cpu = time.thread_time()
            x, seconds, ok, infeasible = today.solve(record)
            cpu = time.thread_time() - cpu
            z = None if x is None else condenser.condensed_point(record, model, x)
            _keep(figures["today"], i, seconds, cpu, ok, infeasible, z, qp)
            guess = condenser.condensed_point(record, model, record.primal)
            for name, backend in backends.items():
                cpu = time.thread_time()
                result = backend.solve(qp.H, qp.f, qp.A, qp.lower, qp.upper, bounds, guess)
                cpu = time.thread_time() - cpu
                ok = result.status == QpStatus.OPTIMAL
                infeasible = result.status == QpStatus.INFEASIBLE
                _keep(figures[name], i, result.solve_seconds, cpu, ok, infeasible, result.x, qp)
    for name in names:
        figures[name]["with_condense"] = figures[name]["cpu"] + condense_seconds
    figures["today"]["with_condense"] = figures["today"]["cpu"]
    return figures


def _keep(figure, i, seconds, cpu, ok, infeasible, z, qp) -> None:
    """Keeps the fastest pass's wall and CPU time of record ``i`` and its answer's figures."""
    figure["seconds"][i] = min(figure["seconds"][i], seconds)
    figure["cpu"][i] = min(figure["cpu"][i], cpu)
    if z is None or not ok:
        figure["infeasible" if infeasible else "failed"][i] = True
        return
    figure["violation"][i] = qp.violation(z)
    figure["cost"][i] = qp.objective(z)


def report(scene: str, figures: dict[str, dict], load: float) -> None:
    """Prints one scene's table: wall and CPU times (ms), violations, cost excess, ratios."""
    costs = np.vstack([f["cost"] for f in figures.values()])
    accurate = np.vstack([f["violation"] for f in figures.values()]) <= 1e-6
    accurate_costs = np.where(accurate, costs, np.inf)
    best = np.where(accurate.any(axis=0), accurate_costs.min(axis=0), np.nan)
    today = np.median(figures["today"]["with_condense"])
    print(f"\n[{scene}] {len(best)} QPs, load average {load:.2f}")
    print(
        f"{'backend':<15}{'wall med':>9}{'p95':>8}{'p99':>8}{'cpu med':>9}{'p95':>8}{'p99':>8}"
        f"{'+cond med':>10}{'p99':>8}{'max viol':>9}{'dcost':>9}{'infs':>5}{'fail':>5}"
        f"{'today/it':>9}{'it/today':>9}"
    )
    for name, f in figures.items():
        wall, cpu, total = 1e3 * f["seconds"], 1e3 * f["cpu"], 1e3 * f["with_condense"]
        excess = np.nanmax(f["cost"] - best) if np.any(np.isfinite(f["cost"] - best)) else np.nan
        ratio = today / np.median(f["with_condense"])
        print(
            f"{name:<15}{np.median(wall):>9.3f}{np.percentile(wall, 95):>8.3f}"
            f"{np.percentile(wall, 99):>8.3f}{np.median(cpu):>9.3f}{np.percentile(cpu, 95):>8.3f}"
            f"{np.percentile(cpu, 99):>8.3f}{np.median(total):>10.3f}"
            f"{np.percentile(total, 99):>8.3f}{np.nanmax(f['violation']):>9.1e}"
            f"{excess:>9.1e}{f['infeasible'].sum():>5d}{f['failed'].sum():>5d}"
            f"{ratio:>9.2f}{1 / ratio:>9.2f}"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", nargs="+", default=["s2", "clutter1000"])
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--backends",
        nargs="+",
        default=["daqp", "piqp", "osqp", "drake-clarabel", "cvxpy-osqp", "cvxpy-daqp"],
    )
    parser.add_argument("--default", default="daqp", help="the backend gated against today's")
    parser.add_argument(
        "--quick", action="store_true", help="S2 only, 20 ticks, one pass, daqp and osqp"
    )
    args = parser.parse_args()
    if args.quick:
        args.scenes, args.ticks, args.repeats = ["s2"], 20, 1
        args.backends = ["daqp", "osqp"]
    if args.default not in args.backends:
        parser.error(f"--default {args.default!r} must be one of --backends")
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    from _report import Target, write_results

    slower, targets, results = [], [], {}
    for scene in args.scenes:
        records = record_scene(scene, args.ticks, args.seed)
        figures = replay(records, args.backends, args.repeats)
        report(scene, figures, os.getloadavg()[0])
        today = float(np.median(figures["today"]["with_condense"]))
        default = float(np.median(figures[args.default]["with_condense"]))
        if default > today:
            slower.append(scene)
        violation = float(np.nanmax(figures[args.default]["violation"]))
        results[scene] = {"today_ms": 1e3 * today, f"{args.default}_ms": 1e3 * default}
        targets += [
            Target(f"{scene}: {args.default} median / today's OSQP", default / today, "<=", 1.0),
            Target(f"{scene}: {args.default} largest violation", violation, "<=", 1e-6, "", True),
        ]
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    print(
        "times in ms, fastest of the passes per QP; cpu: the thread's CPU time; +cond: CPU "
        "time with the per-tick condensation; ratios on +cond medians (today/it > 1: faster "
        "than today's OSQP); dcost: largest cost above the best accurate answer; infs: "
        "reported infeasible; fail: no optimal answer otherwise (iteration limit, error)"
    )
    if slower:
        print(f"default {args.default} slower than today's OSQP at the median on {slower}")
    return write_results("qp_backends", results, targets, quick=args.quick)


if __name__ == "__main__":
    sys.exit(main())
