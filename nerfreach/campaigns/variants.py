"""Planner variants of a campaign, as MPC problem factories for the navigation diagram.

* ``default``: :class:`~nerfreach.planning.MpcProblem` as the scenario configures it.
* ``no_tube`` (the ablation): the same MPC with E(t) ≡ {0} (no reachable-set tube), no
  chord margin (ε = 0) and its rows tightened by a numerical tolerance only
  (``NO_TUBE_TIGHTENING``, solved to ``NO_TUBE_SOLVER_TOLERANCE``). Only the planner is
  changed: the diagram still simulates the scenario's W and E0, and the independent
  clearance check counts what happens. (The fallback's position-hold margin on the last
  segment stays, as ``MpcSettings`` requires; with E(t) ≡ {0} it bounds the hold's own
  transient only.)
* ``cvxpy``: the same QP, stated in CVXPY and solved with OSQP on every tick
  (``MpcSettings.backend = "program"``, ``solver_backend = "cvxpy"``,
  :mod:`nerfreach.planning.qp.cvxpy_backend`).
* ``gcs_open_loop``: no MPC; see :func:`nerfreach.runs.run_open_loop`.
* ``constant_velocity`` (agent scenes): the default MPC, with each agent predicted at its
  measured velocity instead of through its reachable sets (the common-practice baseline: no
  guarantee when the agent does something else).

The factories take the arguments :class:`~nerfreach.systems.MpcController` passes
(``settings, arena, body, goal, obstacles, error_sets, **options``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from nerfreach.agents import AgentRows
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.reach import Box, ErrorSets, LinearSystem, error_sets

__all__ = [
    "NO_TUBE_SOLVER_TOLERANCE",
    "NO_TUBE_TIGHTENING",
    "NoTubeSettings",
    "cvxpy_problem",
    "no_tube_problem",
    "no_tube_settings",
]

NO_TUBE_TIGHTENING = 1e-5
"""``constraint_tightening`` of the ablation (m): a numerical tolerance, not a margin (the
default's tightening is a clearance of its own, which the ablation must not keep)."""

NO_TUBE_SOLVER_TOLERANCE = 1e-7
"""The ablation's ``solver_tolerance`` and ``refinement_tolerance``: well below
``NO_TUBE_TIGHTENING``, so that converged answers pass the untightened exact check."""


@dataclasses.dataclass(frozen=True)
class NoTubeSettings(MpcSettings):
    """``MpcSettings`` whose chord margin is zero (the ablation only; ``MpcSettings`` itself
    refuses a ``separation_margin`` below the exact bound)."""

    @property
    def chord_deviation(self) -> float:
        """0: segments are kept clear at their ends only, as if they were straight chords."""
        return 0.0


def no_tube_settings(settings: MpcSettings) -> NoTubeSettings:
    """``settings`` as :class:`NoTubeSettings`: every field kept but the tightening and the
    solver tolerances, lowered to ``NO_TUBE_TIGHTENING`` and ``NO_TUBE_SOLVER_TOLERANCE``."""
    values = {item.name: getattr(settings, item.name) for item in dataclasses.fields(settings)}
    values["constraint_tightening"] = min(settings.constraint_tightening, NO_TUBE_TIGHTENING)
    for name in ("solver_tolerance", "refinement_tolerance"):
        values[name] = min(values[name], NO_TUBE_SOLVER_TOLERANCE)
    return NoTubeSettings(**values)


def zero_error_sets(settings: MpcSettings) -> ErrorSets:
    """E(t_k) = {0} for k = 0..N (no estimation and no actuation error)."""
    return error_sets(
        LinearSystem.double_integrator(3),
        Box.symmetric(np.zeros(6)),
        Box.symmetric(np.zeros(3)),
        settings.time_step,
        settings.horizon,
    )


def no_tube_problem(
    settings: MpcSettings, arena, body, goal, obstacles, error_sets=None, **options: Any
) -> MpcProblem:
    """The ``no_tube`` problem: E(t) ≡ {0}, ε = 0, whatever error sets the diagram feeds."""
    del error_sets  # the point of the ablation: the planner ignores the reachable sets
    return MpcProblem(
        no_tube_settings(settings),
        arena,
        body,
        goal,
        obstacles,
        zero_error_sets(settings),
        **options,
    )


def cvxpy_problem(
    settings: MpcSettings, arena, body, goal, obstacles, error_sets=None, **options: Any
) -> MpcProblem:
    """The ``cvxpy`` problem: the default QP solved through CVXPY (OSQP) each tick."""
    return MpcProblem(
        dataclasses.replace(settings, backend="program", solver_backend="cvxpy"),
        arena,
        body,
        goal,
        obstacles,
        error_sets,
        **options,
    )


def constant_velocity_problem(
    settings: MpcSettings, arena, body, goal, obstacles, error_sets=None, **options: Any
) -> MpcProblem:
    """The ``constant_velocity`` problem: the default MPC, but the agents' rows predict each
    agent at its measured velocity (``AgentRows`` predictor "constant_velocity"), as common
    practice does; without agents it is the default."""
    extras = [
        extra.with_predictor("constant_velocity") if isinstance(extra, AgentRows) else extra
        for extra in options.pop("extra_separations", ())
    ]
    return MpcProblem(
        settings, arena, body, goal, obstacles, error_sets, extra_separations=extras, **options
    )


PROBLEM_FACTORIES = {
    "default": MpcProblem,
    "no_tube": no_tube_problem,
    "cvxpy": cvxpy_problem,
    "constant_velocity": constant_velocity_problem,
}
"""The MPC problem factory of each closed-loop variant."""
