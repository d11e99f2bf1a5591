"""Running a campaign on Ray: embedded on this machine, or on a cluster with an address.

:func:`evaluate` reads a campaign file, skips the runs whose rows are already in the output
folder, and hands the rest to Ray actors, one per worker. Each actor keeps a
:class:`~nerfreach.campaigns.runner.SceneCache`, so runs that share a scene reuse its
resolved polytopes. The driver writes each row as it comes back (atomically, so a killed
campaign loses at most the runs in flight, which the next start reports as interrupted and
runs again); a worker process that dies during a run gives a ``crashed`` row and is replaced.
A rerun skips the ``ok`` rows and runs the ``error`` and ``crashed`` ones again.
At the end it merges the rows into ``results.csv`` and writes ``summary.md`` and the figures.

Ray's scheduler places the actors; the driver only keeps each actor busy with the next run,
preferring runs whose scene that actor has already resolved.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import socket
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from nerfreach.campaigns.results import (
    interrupted_runs,
    mark_started,
    read_rows,
    write_results_csv,
    write_row,
)
from nerfreach.campaigns.runner import SceneCache, execute_run
from nerfreach.campaigns.schema import RunSpec, load_campaign
from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json

__all__ = ["EvaluationReport", "evaluate"]

CONNECT_TIMEOUT_S = 10.0
"""How long the reachability check of ``--address`` waits for the head node (s)."""

WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}
"""Environment of the workers: one thread each (the runs are the parallelism)."""


@dataclass(frozen=True)
class EvaluationReport:
    """What :func:`evaluate` did."""

    out_dir: Path
    total: int
    """Runs in the campaign."""
    skipped: int
    """Runs whose ``ok`` rows were already there."""
    ran: int
    """Runs executed now."""
    errors: int
    """Rows (of the whole campaign) whose run raised."""
    crashed: int
    """Rows whose worker died during the run."""
    interrupted: tuple[str, ...]
    """Runs a previous, killed campaign left in flight (run again now)."""
    workers: int
    wall_s: float


class _Worker:
    """A Ray actor that runs campaign runs, keeping the scenes it resolved."""

    def __init__(self) -> None:
        self._cache = SceneCache()

    def run(self, run: RunSpec, record: bool) -> dict[str, Any]:
        row = execute_run(self._cache, run, record=record)
        row["scenes_resolved"] = self._cache.resolved_count
        return row


def _check_address(address: str) -> None:
    """Raises a one-line error when the head node of ``address`` does not answer."""
    if address == "auto":
        return
    parsed = urlparse(address if "://" in address else f"tcp://{address}")
    host, port = parsed.hostname, parsed.port
    if not host or not port:
        raise NerfreachError(f"--address {address}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as error:
        raise NerfreachError(
            f"--address {address}: no Ray head node answers at {host}:{port} ({error}); "
            "start one with `ray start --head` or leave --address out to run here"
        ) from None


@contextlib.contextmanager
def _quiet_stderr():
    """Sends file descriptor 2 to a temporary file for the duration (C++ logs included)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def _start_ray(address: str | None, workers: int | None) -> int:
    """Initialises Ray (embedded or joined) and returns the number of workers to use."""
    import ray

    runtime_env = {"env_vars": dict(WORKER_ENV)}
    if address is None:
        count = int(workers or os.cpu_count() or 1)
        ray.init(
            num_cpus=count,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env=runtime_env,
            configure_logging=False,
        )
        return count
    _check_address(address)
    try:
        with _quiet_stderr():  # Ray's C++ client logs every failed attempt to connect
            ray.init(
                address=address,
                log_to_driver=False,
                runtime_env=runtime_env,
                logging_level=logging.WARNING,
            )
    except (ConnectionError, RuntimeError, TimeoutError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise NerfreachError(f"--address {address}: could not join the cluster: {first}") from None
    if workers:
        return int(workers)
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def evaluate(
    campaign_file: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    address: str | None = None,
    record: bool = False,
    progress: bool = True,
    summarize: bool = True,
) -> EvaluationReport:
    """Runs a campaign (resumably) and writes its results, summary and figures.

    Args:
        campaign_file: the campaign YAML (or a packaged campaign's name: ``paper``, ``quick``).
        out_dir: the output folder (created; ``ok`` rows already in it are kept and skipped,
            ``error`` and ``crashed`` ones run again).
        workers: number of Ray actors (default: this machine's CPUs, or the cluster's).
        address: None to run Ray embedded here; ``auto``, ``HOST:PORT`` or
            ``ray://HOST:PORT`` to join a running cluster.
        record: also write each run's ``recording.html`` and ``trajectory.csv``.
        progress: show a tqdm bar (runs done, failures, ETA).
        summarize: write ``summary.md`` and the figures.

    Returns:
        The :class:`EvaluationReport`.

    Raises:
        NerfreachError: for a bad campaign file or an unreachable address (one line).
    """
    if workers is not None and int(workers) < 1:
        raise NerfreachError(f"--workers: expected a positive integer, got {workers}")
    campaign, runs = load_campaign(campaign_file)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    interrupted = tuple(interrupted_runs(out))
    rows = read_rows(out)
    done = {run_id for run_id, row in rows.items() if row.get("status") == "ok"}
    todo = deque(run for run in runs if run.run_id not in done)
    atomic_write_json(
        out / "campaign.json",
        {
            "name": campaign.name,
            "source_file": campaign.source_file,
            "runs": len(runs),
            "scenarios": campaign.scenarios,
            "seeds": campaign.seeds,
            "modes": campaign.modes,
            "actuation_error_scales": campaign.actuation_error_scales,
            "estimation_error_scales": campaign.estimation_error_scales,
            "errors": campaign.errors,
            "error_scales": campaign.error_scales,
            "variants": campaign.variants,
            "duration_s": campaign.duration_s,
            "groups": [dataclasses.asdict(group) for group in campaign.groups],
        },
    )
    if interrupted and progress:
        listed = ", ".join(interrupted[:5]) + (" ..." if len(interrupted) > 5 else "")
        print(
            f"{len(interrupted)} run(s) were in flight when an earlier campaign stopped; "
            f"running them again: {listed}",
            flush=True,
        )
    started = time.perf_counter()
    pending = len(todo)
    count = 0
    if todo:
        count = _run_all(todo, out, address, workers, record, progress, len(runs), campaign.name)
    rows = read_rows(out)
    ordered = [rows[run.run_id] for run in runs if run.run_id in rows]
    write_results_csv(out, ordered)
    if summarize:
        from nerfreach.campaigns.figures import write_figures
        from nerfreach.campaigns.summary import write_summary

        write_summary(out, campaign, ordered, total=len(runs))
        write_figures(out, ordered)
    statuses = [row.get("status") for row in ordered]
    return EvaluationReport(
        out_dir=out,
        total=len(runs),
        skipped=len(runs) - pending,
        ran=pending,
        errors=statuses.count("error"),
        crashed=statuses.count("crashed"),
        interrupted=interrupted,
        workers=count,
        wall_s=time.perf_counter() - started,
    )


def _run_all(
    todo: deque[RunSpec],
    out: Path,
    address: str | None,
    workers: int | None,
    record: bool,
    progress: bool,
    total: int,
    name: str,
) -> int:
    """Runs ``todo`` on Ray actors, writing each row as it arrives; returns the worker count."""
    import ray
    from ray.exceptions import RayActorError, RayTaskError
    from tqdm import tqdm

    count = _start_ray(address, workers)
    try:
        remote_worker = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        count = min(count, len(todo))
        bar = tqdm(
            total=total,
            initial=total - len(todo),
            unit="run",
            desc=name,
            disable=not progress,
            dynamic_ncols=True,
        )
        failures = 0
        inflight: dict[Any, tuple[Any, RunSpec]] = {}

        scenes: dict[Any, set[tuple[str, int]]] = {}  # the scenes each actor has resolved

        def submit(actor) -> None:
            if todo:
                run = _next_run(todo, scenes.setdefault(actor, set()), scenes.values())
                scenes[actor].add(_scene(run))
                mark_started(out, run)
                inflight[actor.run.remote(run, record)] = (actor, run)

        for _ in range(count):
            submit(remote_worker.remote())
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            actor, run = inflight.pop(ready[0])
            try:
                row = ray.get(ready[0])
            except RayActorError as error:  # the worker process died during the run
                row = _failed_row(run, "crashed", error)
                ray.kill(actor)
                scenes.pop(actor, None)
                actor = remote_worker.remote()
            except RayTaskError as error:  # should not happen: execute_run catches errors
                row = _failed_row(run, "error", error)
            write_row(out, row)
            if row.get("status") != "ok":
                failures += 1
            bar.update(1)
            bar.set_postfix(failures=failures, refresh=False)
            submit(actor)
        bar.close()
    finally:
        ray.shutdown()
    return count


def _scene(run: RunSpec) -> tuple[str, int]:
    return (run.scenario_file, run.seed)


def _next_run(todo: deque[RunSpec], own: set, held) -> RunSpec:
    """Takes the next run for an actor out of ``todo``: the first whose scene the actor has
    resolved already, else the first whose scene no actor holds, else the first."""
    held_by_any = set().union(*held)
    chosen = next((run for run in todo if _scene(run) in own), None)
    if chosen is None:
        chosen = next((run for run in todo if _scene(run) not in held_by_any), todo[0])
    todo.remove(chosen)
    return chosen


def _failed_row(run: RunSpec, status: str, error: BaseException) -> dict[str, Any]:
    text = str(error).strip().splitlines()
    return {
        **run.keys(),
        "status": status,
        "error": f"{type(error).__name__}: {text[0] if text else ''}",
        "metrics": {},
        "tick_ms": [],
        "run_wall_s": None,
        "worker": "",
    }
