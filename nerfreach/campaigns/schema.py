"""Typed campaign files: which scenarios, seeds, modes, uncertainty scales and planners to run.

A campaign file is a YAML mapping, read with ``pydrake.common.yaml.yaml_load_typed`` into
:class:`Campaign`; the runs are the Cartesian product of its lists (and of each group's)::

    name: quick
    scenarios: [s2, my_scene.yaml]     # packaged names, or files (relative to this file)
    seeds: [0, 1]
    modes: [facets]                    # MpcSettings.mode values
    agent_controllers: [random]        # agent scenes: override every agent's controller
    actuation_error_scales: [1.0]      # W is scaled by these (planner and simulation alike)
    estimation_error_scales: [1.0]     # E0 likewise
    errors: [random, adversarial]      # the simulated errors' model (a name or a list)
    error_scales: [1, 2, 4]            # W and E0 of the simulation only (not the planner's)
    variants: [default, no_tube]       # planner variants (see VARIANTS)
    duration_s: 10                     # optional: overrides every scenario's duration
    groups:                            # optional: further products, each with its own lists
      - {scenarios: [maze], seeds: [0], modes: [facets, corridor]}

Every mistake is a one-line :class:`~nerfreach.errors.NerfreachError` naming the file and
the field.
"""

import dataclasses
import math
import os
import re
import types
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from nerfreach.agents import CONTROLLERS
from nerfreach.errors import NerfreachError
from nerfreach.package_data import packaged_names
from nerfreach.planning.settings import MPC_MODES
from nerfreach.reach.adversary import ERROR_MODELS
from nerfreach.scenarios import (
    PACKAGED_SCENARIOS,
    ResolvedScenario,
    Scenario,
    load_scenario,
    scenario_path,
)

__all__ = [
    "VARIANTS",
    "Campaign",
    "RunGroup",
    "RunSpec",
    "campaign_path",
    "load_campaign",
]

VARIANTS = ("default", "no_tube", "cvxpy", "gcs_open_loop", "constant_velocity")
"""Planner variants: "default" the reachable-set MPC; "no_tube" the same MPC with E(t) ≡ {0},
no chord margin and no tightening beyond 10 µm, simulated with the real W and E0 (the
ablation); "cvxpy" the same QP written in CVXPY and solved with OSQP each tick;
"gcs_open_loop" a GCS path through Iris regions, tracked open loop; "constant_velocity" the
default MPC predicting each agent at its measured velocity (the common-practice baseline)."""

PACKAGED_CAMPAIGNS = packaged_names("campaigns")
"""Names of the campaign files shipped in this package (``nerfreach/campaigns/*.yaml``)."""


@dataclass
class RunGroup:
    """Lists whose product is a set of runs (a campaign's top level, or one of its groups)."""

    scenarios: list[str] = field(default_factory=list)
    """Packaged scenario names (``s1``, ...) or scenario YAML files; a relative path is
    relative to the campaign file's folder."""

    seeds: list[int] = field(default_factory=list)
    """Seeds (random obstacles, actuation and measurement errors); each >= 0."""

    modes: list[str] = field(default_factory=lambda: ["facets"])
    """``MpcSettings.mode`` values (``facets``, ``corridor``)."""

    actuation_error_scales: list[float] = field(default_factory=lambda: [1.0])
    """Factors on the scenario's actuation error W (>= 0), for the planner and the
    simulation alike."""

    estimation_error_scales: list[float] = field(default_factory=lambda: [1.0])
    """Factors on the scenario's estimation error E0 (>= 0), likewise."""

    errors: list[str] = field(default_factory=lambda: ["random"])
    """Models of the simulated errors (:data:`~nerfreach.reach.adversary.ERROR_MODELS`):
    "random" (seeded, uniform inside W and E0) or "adversarial" (each tick the corner of W
    that pushes toward the nearest obstacle, the corner of E0 that hides the approach). It
    replaces a scenario's own ``dynamics.errors``. A single name counts as a list of one."""

    error_scales: list[float] = field(default_factory=lambda: [1.0])
    """Factors (> 0) on W and E0 for the simulated errors only: the planner keeps the boxes
    it was designed for (after ``actuation_error_scales`` and ``estimation_error_scales``).
    1 is within the design bounds, where the tube's guarantee applies; above 1 is a stress
    test. They multiply a scenario's own ``dynamics.error_scale``. A single number counts as
    a list of one."""

    variants: list[str] = field(default_factory=lambda: ["default"])
    """Planner variants (:data:`VARIANTS`); ``gcs_open_loop`` has no MPC mode and runs under
    the first of ``modes`` only."""

    duration_s: float = 0.0
    """Simulated time of every run (s); 0 keeps each scenario's own ``duration_s``."""

    agent_controllers: list[str] = field(default_factory=list)
    """Agent scenes: run each with every agent under each of these controllers
    (``nerfreach.agents.CONTROLLERS``, e.g. ``[random, adversarial]``); empty: the
    scenario's own."""


@dataclass
class Campaign(RunGroup):
    """A campaign file's contents: the top-level product of lists, plus any ``groups``.

    The top level is a group of its own when it lists scenarios; each entry of ``groups``
    is another (with its own lists and defaults, nothing inherited). A run listed twice is
    run once.
    """

    name: str = "campaign"
    """Name used in the summary's title."""

    groups: list[RunGroup] = field(default_factory=list)
    """Further products of lists (e.g. the hard scenes with fewer seeds and both modes)."""

    source_file: str = ""
    """The file it was read from (set by :func:`load_campaign`; not a YAML key)."""


@dataclass(frozen=True, order=True)
class RunSpec:
    """One run of a campaign: the campaign keys of a results row."""

    scenario: str
    """The scenario's name as listed in the campaign."""
    scenario_file: str
    """The scenario YAML file (absolute)."""
    seed: int
    mode: str
    actuation_error_scale: float
    estimation_error_scale: float
    variant: str
    duration_s: float | None = None
    """Overrides the scenario's duration (None: its own)."""
    errors: str = "random"
    """The simulated errors' model (``dynamics.errors``)."""
    error_scale: float = 1.0
    """Factor on the simulated W and E0 (``dynamics.error_scale``)."""
    agent_controller: str = ""
    """Overrides the controller of every agent of the scenario ("": their own)."""
    packaged: bool = False
    """A packaged scenario: a worker reads its own copy (``scenario_path(scenario)``), so
    machines of a cluster may install the package in different places."""

    def local_scenario_file(self) -> str:
        """The scenario file on the machine that runs the run."""
        return str(scenario_path(self.scenario)) if self.packaged else self.scenario_file

    @property
    def run_id(self) -> str:
        """A file-name-safe key unique within the campaign."""
        text = (
            f"{self.scenario}-seed{self.seed}-{self.mode}-w{self.actuation_error_scale:g}"
            f"-e{self.estimation_error_scale:g}-{self.variant}"
        )
        if self.errors != "random" or self.error_scale != 1.0:
            text += f"-{self.errors}-x{self.error_scale:g}"
        if self.agent_controller:
            text += f"-agents_{self.agent_controller}"
        return re.sub(r"[^A-Za-z0-9_.=-]+", "_", text)

    def keys(self) -> dict[str, object]:
        """The campaign keys of the results row."""
        return {
            "run_id": self.run_id,
            "scenario": self.scenario,
            "seed": self.seed,
            "mode": self.mode,
            "actuation_error_scale": self.actuation_error_scale,
            "estimation_error_scale": self.estimation_error_scale,
            "errors": self.errors,
            "error_scale": self.error_scale,
            "variant": self.variant,
            "agent_controller": self.agent_controller,
        }


def campaign_path(name: str) -> Path:
    """The path of a packaged campaign file (one of :data:`PACKAGED_CAMPAIGNS`)."""
    stem = name[:-5] if name.endswith(".yaml") else name
    path = Path(__file__).resolve().parent / f"{stem}.yaml"
    if stem not in PACKAGED_CAMPAIGNS or not path.is_file():
        raise NerfreachError(
            f"campaign {name!r} is neither a file nor a packaged campaign (expected one of "
            f"{', '.join(PACKAGED_CAMPAIGNS)})"
        )
    return path


def load_campaign(path: str | os.PathLike) -> tuple[Campaign, list[RunSpec]]:
    """Reads and validates a campaign file and lists its runs.

    Args:
        path: the campaign YAML file, or a packaged campaign's name.

    Returns:
        The campaign (scenario entries as given) and its runs, in a fixed order.

    Raises:
        NerfreachError: one line naming the file and the field.
    """
    path = Path(path)
    if not path.is_file():
        path = campaign_path(str(path))
    try:
        raw = yaml_load(filename=str(path))
    except Exception as error:
        raise NerfreachError(f"{path}: not valid YAML: {_first_line(error)}") from None
    if not isinstance(raw, dict):
        raise NerfreachError(f"{path}: expected a mapping of campaign fields")
    allowed = [item.name for item in dataclasses.fields(Campaign) if item.name != "source_file"]
    for key in raw:
        if key not in allowed:
            raise NerfreachError(
                f"{path}: {key}: unknown key (expected one of: {', '.join(allowed)})"
            )
    _check_lists(raw, "", path)
    _accept_scalars(raw, "", path)
    groups = raw.get("groups", [])
    if not isinstance(groups, list):
        raise NerfreachError(f"{path}: groups: expected a list of mappings, got {groups!r}")
    group_keys = [item.name for item in dataclasses.fields(RunGroup)]
    for index, group in enumerate(groups):
        if not isinstance(group, dict):
            raise NerfreachError(f"{path}: groups[{index}]: expected a mapping, got {group!r}")
        for key in group:
            if key not in group_keys:
                raise NerfreachError(
                    f"{path}: groups[{index}].{key}: unknown key (expected one of: "
                    f"{', '.join(group_keys)})"
                )
        _check_lists(group, f"groups[{index}].", path)
        _accept_scalars(group, f"groups[{index}].", path)
    try:
        campaign = yaml_load_typed(schema=Campaign, data=yaml_dump(raw), defaults=Campaign())
    except Exception as error:
        raise NerfreachError(f"{path}: {_first_line(error)}") from None
    campaign = dataclasses.replace(campaign, source_file=str(path))
    return campaign, expand_runs(campaign)


def _check_lists(raw: dict, prefix: str, path: Path) -> None:
    for key in ("scenarios", "seeds", "modes", "variants"):
        if key in raw and not isinstance(raw[key], list):
            raise NerfreachError(f"{path}: {prefix}{key}: expected a list, got {raw[key]!r}")


def _accept_scalars(raw: dict, prefix: str, path: Path) -> None:
    """Reads a single ``errors`` name or ``error_scales`` number as a list of one (in place),
    refusing a bad single value under the field's own name."""
    value = raw.get("errors")
    if value is not None and not isinstance(value, list):
        if value not in ERROR_MODELS:
            raise NerfreachError(
                f"{path}: {prefix}errors: expected one of {', '.join(ERROR_MODELS)} (or a list "
                f"of them), got {value!r}"
            )
        raw["errors"] = [value]
    value = raw.get("error_scales")
    if value is not None and not isinstance(value, list):
        number = _as_number(value)
        if number is None or not (math.isfinite(number) and number > 0):
            raise NerfreachError(
                f"{path}: {prefix}error_scales: expected a finite number > 0 (or a list of "
                f"them), got {value!r}"
            )
        raw["error_scales"] = [number]


def _as_number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        return None
    try:
        return float(value)
    except ValueError:
        return None


def expand_runs(campaign: Campaign) -> list[RunSpec]:
    """Validates ``campaign`` and returns its runs: the top level's (when it lists
    scenarios), then each group's, each scenario-major, then seed, mode, scales, error model,
    error scale, variant."""
    where = campaign.source_file or f"campaign {campaign.name!r}"
    groups: list[tuple[str, RunGroup]] = []
    if campaign.scenarios or not campaign.groups:
        groups.append(("", campaign))
    groups += [(f"groups[{index}].", group) for index, group in enumerate(campaign.groups)]
    runs: list[RunSpec] = []
    seen: set[str] = set()
    files: dict[str, str] = {}
    for prefix, group in groups:
        for run in _group_runs(group, prefix, where, campaign.source_file):
            if files.setdefault(run.scenario, run.scenario_file) != run.scenario_file:
                raise NerfreachError(
                    f"{where}: {prefix}scenarios: two scenario files are both named "
                    f"{run.scenario!r} (rename one)"
                )
            if run.run_id not in seen:
                seen.add(run.run_id)
                runs.append(run)
    return runs


def _group_runs(group: RunGroup, prefix: str, where: str, source_file: str) -> list[RunSpec]:
    def fail(name: str, message: str) -> NerfreachError:
        return NerfreachError(f"{where}: {prefix}{name}: {message}")

    if not group.scenarios:
        raise fail("scenarios", "expected at least one scenario")
    if not group.seeds:
        raise fail("seeds", "expected at least one seed (an empty list runs nothing)")
    for index, seed in enumerate(group.seeds):
        if seed < 0:
            raise fail(f"seeds[{index}]", f"expected a non-negative integer, got {seed}")
    if len(set(group.seeds)) != len(group.seeds):
        raise fail("seeds", "expected distinct seeds")
    for name, values, allowed in (
        ("modes", group.modes, MPC_MODES),
        ("variants", group.variants, VARIANTS),
        ("errors", group.errors, ERROR_MODELS),
    ):
        if not values:
            raise fail(name, f"expected at least one of {', '.join(allowed)}")
        for index, value in enumerate(values):
            if value not in allowed:
                raise fail(
                    f"{name}[{index}]", f"expected one of {', '.join(allowed)}, got {value!r}"
                )
    for name in ("actuation_error_scales", "estimation_error_scales"):
        values = getattr(group, name)
        if not values:
            raise fail(name, "expected at least one scale (1.0: the scenario's own)")
        for index, value in enumerate(values):
            if not (math.isfinite(value) and value >= 0):
                raise fail(f"{name}[{index}]", f"expected a finite number >= 0, got {value!r}")
    if not group.error_scales:
        raise fail("error_scales", "expected at least one scale (1: the design bounds)")
    for index, value in enumerate(group.error_scales):
        if not (math.isfinite(value) and value > 0):
            raise fail(f"error_scales[{index}]", f"expected a finite number > 0, got {value!r}")
    for index, value in enumerate(group.agent_controllers):
        if value not in CONTROLLERS:
            raise fail(
                f"agent_controllers[{index}]",
                f"expected one of {', '.join(CONTROLLERS)}, got {value!r}",
            )
    if not (math.isfinite(group.duration_s) and group.duration_s >= 0):
        raise fail(
            "duration_s",
            f"expected a number >= 0 (0: each scenario's own), got {group.duration_s!r}",
        )

    folder = Path(source_file).resolve().parent if source_file else Path.cwd()
    scenarios = []
    for index, entry in enumerate(group.scenarios):
        scenario_file = _scenario_file(
            entry, folder, lambda message, i=index: fail(f"scenarios[{i}]", message)
        )
        scenario = load_scenario(scenario_file)
        for w_scale in group.actuation_error_scales:
            _check_scaled(scenario, w_scale, fail)
            for e_scale in group.estimation_error_scales:
                _check_planner_accepts(scenario, w_scale, e_scale, fail)
        scenarios.append((entry, str(scenario_file)))

    duration = float(group.duration_s) if group.duration_s > 0 else None
    runs = [
        RunSpec(
            scenario=Path(entry).stem if entry.endswith(".yaml") else entry,
            scenario_file=scenario_file,
            seed=int(seed),
            mode=mode,
            actuation_error_scale=float(w_scale),
            estimation_error_scale=float(e_scale),
            variant=variant,
            duration_s=duration,
            agent_controller=controller,
            packaged=entry in PACKAGED_SCENARIOS,
            errors=errors,
            error_scale=float(error_scale),
        )
        for entry, scenario_file in scenarios
        for seed in group.seeds
        for mode in group.modes
        for w_scale in group.actuation_error_scales
        for e_scale in group.estimation_error_scales
        for errors in group.errors
        for error_scale in group.error_scales
        for variant in group.variants
        for controller in group.agent_controllers or [""]
        # The open loop has no MPC mode: it runs once, under the first mode listed.
        if not (variant == "gcs_open_loop" and mode != group.modes[0])
    ]
    return runs


def scaled_scenario(scenario: Scenario, run: RunSpec) -> Scenario:
    """``scenario`` with the run's seed, W and E0 scales, simulated errors and duration."""
    dynamics = scenario.dynamics
    dynamics = dataclasses.replace(
        dynamics,
        actuation_error=dynamics.actuation_error * run.actuation_error_scale,
        estimation_error_position=dynamics.estimation_error_position * run.estimation_error_scale,
        estimation_error_velocity=dynamics.estimation_error_velocity * run.estimation_error_scale,
        errors=run.errors,
        error_scale=dynamics.error_scale * run.error_scale,
    )
    changes: dict[str, object] = {"dynamics": dynamics, "seed": run.seed}
    if run.duration_s is not None:
        changes["duration_s"] = run.duration_s
    return dataclasses.replace(scenario, **changes)


def _scenario_file(entry: str, folder: Path, fail) -> Path:
    if entry.endswith(".yaml") or "/" in entry or os.sep in entry:
        path = Path(entry).expanduser()
        path = path if path.is_absolute() else folder / path
        if not path.is_file():
            raise fail(f"scenario file {path} does not exist")
        return path
    if entry not in PACKAGED_SCENARIOS:
        raise fail(
            f"unknown scenario name {entry!r} (expected a YAML file or one of "
            f"{', '.join(PACKAGED_SCENARIOS)})"
        )
    return scenario_path(entry)


def _check_scaled(scenario: Scenario, scale: float, fail) -> None:
    dynamics = scenario.dynamics
    if dynamics.actuation_error * scale >= dynamics.max_acceleration:
        raise fail(
            "actuation_error_scales",
            f"scale {scale:g} makes {scenario.name}'s actuation error "
            f"{dynamics.actuation_error * scale:g} >= max_acceleration "
            f"{dynamics.max_acceleration:g} (U ⊖ W would be empty)",
        )


def _check_planner_accepts(scenario: Scenario, w_scale: float, e_scale: float, fail) -> None:
    """Raises when the scaled W and E0 give settings that ``MpcSettings`` refuses (e.g. a
    position hold that could saturate), before any run starts."""
    run = RunSpec(scenario.name, "", scenario.seed, "facets", w_scale, e_scale, "default")
    scaled = scaled_scenario(scenario, run)
    # ResolvedScenario.mpc_settings reads only ``mpc`` and ``dynamics``: no need to resolve
    # the scene's polytopes here.
    view = types.SimpleNamespace(mpc=scaled.mpc, dynamics=scaled.dynamics)
    try:
        ResolvedScenario.mpc_settings(view)  # type: ignore[arg-type]
    except NerfreachError as error:
        raise fail(
            "actuation_error_scales",
            f"with estimation_error_scales {e_scale:g}: W × {w_scale:g} and E0 × {e_scale:g} "
            f"give {scenario.name} planner settings that are refused: {error}",
        ) from None


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__
