"""One campaign run: the scene (cached per worker), the planner variant, the results row.

:class:`SceneCache` keeps the resolved scenes a worker has seen, keyed by scenario file and
seed, so runs that share a scene (other modes, scales or variants) do not resolve its
polytopes again; the W and E0 scales only change the uncertainty model, never the geometry.
:func:`execute_run` runs one :class:`~nerfreach.campaigns.schema.RunSpec` and returns its row
(never raises for a failed run: the row says ``status: error``).
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
import traceback
from collections import OrderedDict
from typing import Any

import numpy as np

from nerfreach.campaigns.schema import RunSpec, scaled_scenario
from nerfreach.errors import NerfreachError
from nerfreach.scenarios import ResolvedScenario, load_scenario, resolve_scenario

__all__ = ["ROW_STATUSES", "SceneCache", "execute_run", "run_scene"]

ROW_STATUSES = ("ok", "error", "crashed")
"""A row's ``status``: "ok" (the run finished; its metrics say how it went), "error" (the run
raised; ``error`` has the message) or "crashed" (the worker process died during the run)."""


class SceneCache:
    """Resolved scenes by (scenario file, seed), least recently used dropped past ``size``."""

    def __init__(self, size: int = 32) -> None:
        self._size = int(size)
        self._scenes: OrderedDict[tuple[str, int], ResolvedScenario] = OrderedDict()
        self.resolved_count = 0
        """How many scenes this cache resolved (the rest were reused)."""

    def get(self, scenario_file: str, seed: int) -> ResolvedScenario:
        """The resolved scene of ``scenario_file`` with ``seed`` (its own uncertainty)."""
        key = (str(scenario_file), int(seed))
        if key in self._scenes:
            self._scenes.move_to_end(key)
            return self._scenes[key]
        resolved = resolve_scenario(load_scenario(scenario_file, seed=int(seed)))
        self.resolved_count += 1
        self._scenes[key] = resolved
        while len(self._scenes) > self._size:
            self._scenes.popitem(last=False)
        return resolved


def run_scene(cache: SceneCache, run: RunSpec) -> ResolvedScenario:
    """The run's scene: the cached geometry with the run's W, E0, seed, duration and mode."""
    base = cache.get(run.local_scenario_file(), run.seed)
    scenario = scaled_scenario(base.scenario, run)
    mpc = base.mpc
    if any(item.name == "mode" for item in dataclasses.fields(mpc)):
        mpc = dataclasses.replace(mpc, mode=run.mode)
        scenario = dataclasses.replace(scenario, mpc=mpc)
    elif run.mode != "facets":
        raise NerfreachError(
            f"mode {run.mode!r}: this version's scenarios have no mpc.mode (facets only)"
        )
    agents = base.agents
    if run.agent_controller:
        agents = tuple(
            dataclasses.replace(
                agent, policy=dataclasses.replace(agent.policy, controller=run.agent_controller)
            )
            for agent in agents
        )
    return dataclasses.replace(
        base, scenario=scenario, dynamics=scenario.dynamics, mpc=mpc, agents=agents
    )


def execute_run(cache: SceneCache, run: RunSpec, record: bool = False) -> dict[str, Any]:
    """Runs ``run`` and returns its results row (see :mod:`nerfreach.campaigns.results`).

    Args:
        cache: the worker's scene cache.
        run: the run.
        record: also return the run's ``recording.html`` and ``trajectory.csv`` texts under
            ``files`` (the campaign writes them beside the row).
    """
    from nerfreach.campaigns.variants import PROBLEM_FACTORIES
    from nerfreach.runs import run_navigation, run_open_loop

    row: dict[str, Any] = {**run.keys(), "status": "ok", "error": ""}
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    started = time.perf_counter()
    try:
        resolved = run_scene(cache, run)
        if run.variant == "gcs_open_loop":
            result = run_open_loop(resolved, record=record)
        else:
            result = run_navigation(
                resolved, record=record, problem_factory=PROBLEM_FACTORIES[run.variant]
            )
        row["metrics"] = result.metrics.to_dict()
        row["tick_ms"] = [float(value) for value in np.asarray(result.solve_ms).ravel()]
        if record:
            files = {"trajectory.csv": result.trajectory.to_csv()}
            if result.meshcat is not None:
                files["recording.html"] = result.meshcat.StaticHtml()
            row["files"] = files
    except Exception as error:
        row["status"] = "error"
        lines = str(error).strip().splitlines()
        row["error"] = f"{type(error).__name__}: {lines[0] if lines else ''}"
        row["traceback"] = traceback.format_exc(limit=8)
        row["metrics"] = {}
        row["tick_ms"] = []
    row["run_wall_s"] = time.perf_counter() - started
    return row
