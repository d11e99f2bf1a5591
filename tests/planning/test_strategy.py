"""The MPC's one loop over a separation strategy, and the extension point for extra rows."""

from __future__ import annotations

import numpy as np

from nerfreach.planning.mpc.constraints import TickRows
from nerfreach.planning.mpc.facet_strategy import FacetRecord
from nerfreach.planning.mpc.strategy import (
    Candidate,
    CompositeRecord,
    RowContext,
    SeparationTick,
    TickContext,
)


class _Wall:
    """An extra strategy: the plane x <= limit, inflated by the robot's tube and chord margin
    as any row (one candidate a tick, its record the number of the tick)."""

    def __init__(self, context: RowContext, limit: float) -> None:
        self.context, self.limit, self.ticks = context, limit, 0
        normal = np.array([[-1.0, 0.0, 0.0]])
        tube = context.tube_support(-normal)  # (N, 1): the error that pushes along +x
        self.offsets = -limit + tube + context.margins(normal)[None, :]

    def tick(self, context: TickContext) -> SeparationTick:
        N = self.context.horizon
        rows = TickRows(
            np.tile([[[-1.0, 0.0, 0.0]]], (N, 1, 1)), self.offsets.copy(), np.zeros((N, 1), int)
        )
        self.ticks += 1
        return SeparationTick([Candidate(lambda: rows, _TickRecord(self.ticks))])

    def start_violations(self, position: np.ndarray) -> list[str]:
        return [] if position[0] <= self.limit else ["wall"]


class _TickRecord:
    def __init__(self, tick: int) -> None:
        self.tick = tick

    def shifted(self, shift: int) -> _TickRecord:
        return self


def test_an_extra_strategy_is_imposed_with_the_static_one(mpc_scene):
    """A wall given as an extra strategy: every plan keeps both ends of every segment behind
    it by the tube (so the continuous path too), keeps the obstacles' facet rows, and records
    both parts; without it the same run crosses the wall."""
    limit = 2.0
    walls: list[_Wall] = []

    def wall(context: RowContext) -> _Wall:
        walls.append(_Wall(context, limit))
        return walls[-1]

    free = mpc_scene.problem()
    walled = mpc_scene.problem(extra_separations=[wall])
    s = walled.settings
    crossed = False
    for problem in (free, walled):
        state = mpc_scene.start.copy()
        for tick in range(60):
            plan = problem.solve(state, tick * s.time_step)
            if problem is free:
                crossed |= bool(plan.positions[:, 0].max() > limit)
                state = mpc_scene.exact_step(state, plan.inputs[0], s.time_step)
                continue
            assert isinstance(plan.separation, CompositeRecord)
            facets, extra = plan.separation.parts
            assert isinstance(facets, FacetRecord) and isinstance(extra, _TickRecord)
            if not plan.fallback:
                assert extra.tick == tick + 1
                mpc_scene.check_plan_constraints(problem, _facets_only(plan), state)
                tube = walls[0].offsets[:, 0] + limit  # the inflation of each segment
                assert np.all(plan.positions[:-1, 0] <= limit - tube + 1e-9)
                assert np.all(plan.positions[1:, 0] <= limit - tube + 1e-9)
            state = mpc_scene.exact_step(state, plan.inputs[0], s.time_step)
    assert crossed, "the free run never crossed the wall: the test cannot fail"
    assert walled.initial_state_violations(np.array([2.5, 0.6, 0.6, 0, 0, 0])) == ["wall"]


def _facets_only(plan):
    """The plan with its record narrowed to the facets (for the scene's facet check)."""
    import dataclasses

    return dataclasses.replace(plan, separation=plan.separation.parts[0])
