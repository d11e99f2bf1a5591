"""Reading scenario YAML files into :class:`~nerfreach.scenarios.schema.Scenario`.

Usage::

    from nerfreach.scenarios import load_scenario, scenario_path

    scenario = load_scenario(scenario_path("s1"), seed=3)   # packaged S1, seed overridden
    scenario = load_scenario("my_run.yaml")

Files are parsed with ``pydrake.common.yaml.yaml_load`` and the raw YAML is walked against the
schema's type hints into the dataclasses (merged onto their defaults, as Drake's
``yaml_load_typed`` does, which reads no ``Literal`` types), so that unknown keys, wrong types
and choices outside a ``Literal`` are one-line ``NerfreachError`` messages that name the file
and the full field path. Relative object paths are made absolute against the YAML's folder.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_load

from nerfreach.errors import NerfreachError
from nerfreach.package_data import packaged_names
from nerfreach.planning.settings import MPC_MODES
from nerfreach.reach.adversary import ERROR_MODELS
from nerfreach.scenarios.schema import (
    OBJECT_KINDS,
    RESERVED_KEYS,
    WALL_AXES,
    ObjectSpec,
    Scenario,
    field_names,
)

__all__ = ["PACKAGED_SCENARIOS", "load_scenario", "scenario_path", "validate_scenario"]

PACKAGED_SCENARIOS = packaged_names("scenarios")
"""Names of the scenario files shipped in this package (``nerfreach/scenarios/*.yaml``)."""


def scenario_path(name: str) -> Path:
    """The path of a packaged scenario file (one of :data:`PACKAGED_SCENARIOS`; a ".yaml"
    suffix is optional)."""
    stem = name[:-5] if name.endswith(".yaml") else name
    path = Path(__file__).resolve().parent / f"{stem}.yaml"
    if stem not in PACKAGED_SCENARIOS or not path.is_file():
        raise NerfreachError(
            f"scenario name {name!r} is not a packaged scenario (expected one of "
            f"{', '.join(PACKAGED_SCENARIOS)})"
        )
    return path


def load_scenario(path: str | os.PathLike, seed: int | None = None) -> Scenario:
    """Reads and validates a scenario file.

    Args:
        path: The YAML file.
        seed: When given, replaces the file's ``seed``.

    Returns:
        The scenario, with object paths made absolute and ``source_file`` set.

    Raises:
        NerfreachError: one line naming the file and field, for a missing or unparsable file,
            unknown keys, wrong types, or out-of-range values (see :func:`validate_scenario`).
    """
    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"scenario file {path} does not exist")
    try:
        raw = yaml_load(filename=str(path))
    except Exception as error:  # yaml raises several parser error types
        raise NerfreachError(f"{path}: not valid YAML: {_first_line(error)}") from None
    if not isinstance(raw, dict):
        raise NerfreachError(
            f"{path}: expected a mapping of scenario fields, got {type(raw).__name__}"
        )
    scenario = _typed(raw, Scenario, Scenario(), "", path)
    assert isinstance(scenario, Scenario)
    folder = path.resolve().parent
    scenario = dataclasses.replace(
        scenario,
        goal=_absolute(scenario.goal, folder),
        body=_absolute(scenario.body, folder),
        obstacles=[_absolute(item, folder) for item in scenario.obstacles],
        agents=[
            dataclasses.replace(item, shape=_absolute(item.shape, folder))
            for item in scenario.agents
        ],
        source_file=str(path),
    )
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise NerfreachError(f"seed: expected a non-negative integer, got {seed!r}")
        scenario = dataclasses.replace(scenario, seed=seed)
    validate_scenario(scenario)
    return scenario


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _absolute(spec, folder: Path):
    """``spec`` (anything with a ``path``) with its path made absolute against ``folder``."""
    if spec.path and not Path(spec.path).expanduser().is_absolute():
        return dataclasses.replace(spec, path=str(folder / spec.path))
    if spec.path:
        return dataclasses.replace(spec, path=str(Path(spec.path).expanduser()))
    return spec


# ----------------------------------------------------------------------------- raw YAML walk


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _describe(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value: object) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, str):  # Drake's typed loader reads 1e3 (a YAML 1.1 string) as 1000.0
        try:
            float(value)
        except ValueError:
            return False
        return True
    return False


def _typed(value: object, schema: object, default: object, where: str, path: Path) -> object:
    """``value`` (raw YAML) as ``schema``, merged onto ``default``: a mapping sets the fields
    it names and keeps the others of ``default`` (as ``yaml_load_typed`` does), a list is
    read element by element from the element type's defaults.

    Raises:
        NerfreachError: at the first key, type or ``Literal`` choice that ``schema``
            rejects, naming the file and the full field path.
    """
    origin = typing.get_origin(schema)
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise NerfreachError(
                f"{path}: {where or 'file'}: expected a mapping, got {_describe(value)}"
            )
        names = field_names(schema)  # type: ignore[arg-type]
        allowed = [name for name in names if not (schema is Scenario and name in RESERVED_KEYS)]
        hints = typing.get_type_hints(schema)
        changes = {}
        for key, item in value.items():
            if key not in allowed:
                raise NerfreachError(
                    f"{path}: {_join(where, str(key))}: unknown key (expected one of: "
                    f"{', '.join(allowed)})"
                )
            changes[key] = _typed(item, hints[key], getattr(default, key), _join(where, key), path)
        return dataclasses.replace(default, **changes)  # type: ignore[type-var]
    if origin in (list, typing.List):  # noqa: UP006
        if not isinstance(value, list):
            raise NerfreachError(f"{path}: {where}: expected a list, got {_describe(value)}")
        (element,) = typing.get_args(schema)
        return [
            _typed(item, element, element() if dataclasses.is_dataclass(element) else None,
                   f"{where}[{index}]", path)
            for index, item in enumerate(value)
        ]  # fmt: skip
    if origin is typing.Literal:
        choices = typing.get_args(schema)
        if value not in choices:
            expected = ", ".join(str(choice) for choice in choices)
            raise NerfreachError(
                f"{path}: {where}: expected one of {expected}, got {_describe(value)}"
            )
        return value
    if schema is float:
        if not _is_number(value):
            raise NerfreachError(f"{path}: {where}: expected a number, got {_describe(value)}")
        return float(value)  # type: ignore[arg-type]
    if schema is int:
        integral = isinstance(value, int) and not isinstance(value, bool)
        if isinstance(value, float) and value.is_integer():
            integral = True
        if not integral:
            raise NerfreachError(f"{path}: {where}: expected an integer, got {_describe(value)}")
        return int(value)  # type: ignore[arg-type]
    if schema is bool:
        if not isinstance(value, bool):
            raise NerfreachError(f"{path}: {where}: expected true or false, got {_describe(value)}")
        return value
    if schema is str:
        if not isinstance(value, str):
            raise NerfreachError(f"{path}: {where}: expected a string, got {_describe(value)}")
        return value
    raise TypeError(f"scenario schema type {schema!r} is not supported")  # a schema bug


# ----------------------------------------------------------------------------- value checks


def _origin(scenario: Scenario) -> str:
    return scenario.source_file or f"scenario {scenario.name!r}"


def _fail(scenario: Scenario, where: str, message: str) -> typing.NoReturn:
    raise NerfreachError(f"{_origin(scenario)}: {where}: {message}")


def _check_vector(scenario: Scenario, where: str, value: list[float], minimum=None, strict=False):
    if len(value) != 3 or not all(math.isfinite(float(item)) for item in value):
        _fail(scenario, where, f"expected 3 finite numbers [x, y, z], got {_describe(value)}")
    if minimum is not None:
        bad = [item for item in value if (item <= minimum if strict else item < minimum)]
        if bad:
            relation = ">" if strict else ">="
            _fail(scenario, where, f"expected each entry {relation} {minimum:g}, got {value}")


def _check_scalar(scenario: Scenario, where: str, value: float, minimum: float, strict: bool):
    if not math.isfinite(float(value)) or (value <= minimum if strict else value < minimum):
        relation = ">" if strict else ">="
        _fail(scenario, where, f"expected a finite number {relation} {minimum:g}, got {value!r}")


def _check_object(scenario: Scenario, where: str, spec: ObjectSpec, allowed: tuple[str, ...]):
    if spec.kind not in allowed:
        _fail(
            scenario,
            f"{where}.kind",
            f"expected one of {', '.join(allowed)}, got {spec.kind!r}",
        )
    _check_vector(scenario, f"{where}.position", spec.position)
    _check_scalar(scenario, f"{where}.scale", spec.scale, 0.0, strict=True)
    if spec.kind == "box":
        _check_vector(scenario, f"{where}.size", spec.size, minimum=0.0, strict=True)
    elif spec.kind == "point":
        _check_scalar(scenario, f"{where}.tolerance", spec.tolerance, 0.0, strict=True)
    elif spec.kind == "builtin":
        from nerfreach.nerf.capture.objects import OBJECTS

        if spec.name not in OBJECTS:
            _fail(
                scenario,
                f"{where}.name",
                f"expected a built-in object ({', '.join(sorted(OBJECTS))}), got {spec.name!r}",
            )
    elif spec.kind in ("hull", "mesh"):
        if not spec.path:
            _fail(scenario, f"{where}.path", f"a {spec.kind!r} object needs a file path")
        if not Path(spec.path).is_file():
            _fail(scenario, f"{where}.path", f"file {spec.path} does not exist")


def _check_pair(scenario: Scenario, where: str, value: list[float], positive: bool = False):
    if len(value) != 2 or not all(math.isfinite(float(item)) for item in value):
        _fail(scenario, where, f"expected 2 finite numbers [u, v], got {_describe(value)}")
    if positive and any(item <= 0 for item in value):
        _fail(scenario, where, f"expected each entry > 0, got {value}")


def _check_walls(scenario: Scenario) -> None:
    for index, wall in enumerate(scenario.walls):
        where = f"walls[{index}]"
        if wall.axis not in WALL_AXES:
            _fail(
                scenario,
                f"{where}.axis",
                f"expected one of {', '.join(WALL_AXES)}, got {wall.axis!r}",
            )
        _check_scalar(scenario, f"{where}.position", wall.position, -math.inf, strict=True)
        _check_scalar(scenario, f"{where}.thickness", wall.thickness, 0.0, strict=True)
        for number, opening in enumerate(wall.openings):
            _check_pair(scenario, f"{where}.openings[{number}].center", opening.center)
            _check_pair(scenario, f"{where}.openings[{number}].size", opening.size, True)


def _check_pillars(scenario: Scenario) -> None:
    pillars = scenario.pillars
    if pillars.count < 0:
        _fail(scenario, "pillars.count", f"expected >= 0, got {pillars.count}")
    _check_scalar(scenario, "pillars.side", pillars.side, 0.0, strict=True)
    _check_scalar(scenario, "pillars.height", pillars.height, 0.0, strict=False)
    _check_pair(scenario, "pillars.lower", pillars.lower)
    _check_pair(scenario, "pillars.upper", pillars.upper)
    for axis, (low, high) in enumerate(zip(pillars.lower, pillars.upper, strict=True)):
        if high < low:
            _fail(
                scenario,
                "pillars.upper",
                f"expected each entry >= pillars.lower (axis {axis}: {high:g} < {low:g})",
            )
    _check_scalar(scenario, "pillars.min_spacing", pillars.min_spacing, 0.0, strict=False)
    _check_scalar(scenario, "pillars.clearance", pillars.clearance, 0.0, strict=False)
    if pillars.max_tries < pillars.count:
        _fail(
            scenario,
            "pillars.max_tries",
            f"expected >= count ({pillars.count}), got {pillars.max_tries}",
        )


def validate_scenario(scenario: Scenario) -> None:
    """Checks every field's value (not the geometry; see ``resolve_scenario`` for that).

    Raises:
        NerfreachError: naming the scenario's file (or name) and the field.
    """
    _check_vector(scenario, "arena.lower", scenario.arena.lower)
    _check_vector(scenario, "arena.upper", scenario.arena.upper)
    for axis, (low, high) in enumerate(
        zip(scenario.arena.lower, scenario.arena.upper, strict=True)
    ):
        if high <= low:
            _fail(
                scenario,
                "arena.upper",
                f"expected each entry > arena.lower (axis {axis}: {high:g} <= {low:g})",
            )
    _check_vector(scenario, "start.position", scenario.start.position)
    _check_vector(scenario, "start.velocity", scenario.start.velocity)
    _check_object(scenario, "goal", scenario.goal, OBJECT_KINDS)
    _check_object(scenario, "body", scenario.body, ("box", "hull", "builtin", "mesh"))
    for index, spec in enumerate(scenario.obstacles):
        _check_object(scenario, f"obstacles[{index}]", spec, ("box", "hull", "builtin", "mesh"))
    random = scenario.random_obstacles
    if random.count < 0:
        _fail(scenario, "random_obstacles.count", f"expected >= 0, got {random.count}")
    _check_vector(scenario, "random_obstacles.min_size", random.min_size, 0.0, strict=True)
    _check_vector(scenario, "random_obstacles.max_size", random.max_size, 0.0, strict=True)
    for axis, (low, high) in enumerate(zip(random.min_size, random.max_size, strict=True)):
        if high < low:
            _fail(
                scenario,
                "random_obstacles.max_size",
                f"expected each entry >= min_size (axis {axis}: {high:g} < {low:g})",
            )
    _check_scalar(scenario, "random_obstacles.clearance", random.clearance, 0.0, strict=False)
    if random.max_tries < random.count:
        _fail(
            scenario,
            "random_obstacles.max_tries",
            f"expected >= count ({random.count}), got {random.max_tries}",
        )
    _check_walls(scenario)
    _check_pillars(scenario)
    dynamics = scenario.dynamics
    _check_scalar(scenario, "dynamics.actuation_error", dynamics.actuation_error, 0.0, False)
    _check_scalar(
        scenario, "dynamics.max_acceleration", dynamics.max_acceleration, 0.0, strict=True
    )
    if dynamics.max_acceleration <= dynamics.actuation_error:
        _fail(
            scenario,
            "dynamics.max_acceleration",
            f"expected > actuation_error ({dynamics.actuation_error:g}) so that U ⊖ W is not "
            f"empty, got {dynamics.max_acceleration:g}",
        )
    _check_scalar(scenario, "dynamics.max_speed", dynamics.max_speed, 0.0, strict=True)
    _check_scalar(
        scenario,
        "dynamics.estimation_error_position",
        dynamics.estimation_error_position,
        0.0,
        strict=False,
    )
    _check_scalar(
        scenario,
        "dynamics.estimation_error_velocity",
        dynamics.estimation_error_velocity,
        0.0,
        strict=False,
    )
    if dynamics.errors not in ERROR_MODELS:  # a programmatic change (YAML's: on loading)
        expected = ", ".join(ERROR_MODELS)
        _fail(scenario, "dynamics.errors", f"expected one of {expected}, got {dynamics.errors!r}")
    _check_scalar(scenario, "dynamics.error_scale", dynamics.error_scale, 0.0, strict=True)
    mpc = scenario.mpc
    if mpc.horizon < 1:
        _fail(scenario, "mpc.horizon", f"expected >= 1, got {mpc.horizon}")
    _check_scalar(scenario, "mpc.control_period_s", mpc.control_period_s, 0.0, strict=True)
    for name in ("goal_weight", "running_goal_weight", "input_weight"):
        _check_scalar(scenario, f"mpc.{name}", getattr(mpc, name), 0.0, strict=False)
    _check_scalar(scenario, "mpc.hold_stiffness", mpc.hold_stiffness, 0.0, strict=True)
    if mpc.mode not in MPC_MODES:  # a programmatic change (the YAML's is checked on loading)
        _fail(scenario, "mpc.mode", f"expected one of {', '.join(MPC_MODES)}, got {mpc.mode!r}")
    if mpc.global_guide and mpc.mode == "corridor":
        # The corridor's carrot and the guide's would pull apart (the robot stalled).
        reason = "the corridor's route guides it; the global guide is for mpc.mode facets"
        _fail(scenario, "mpc.global_guide", f"expected false with mpc.mode corridor ({reason})")
    _check_scalar(scenario, "mpc.route_resolution", mpc.route_resolution, 0.0, strict=True)
    _check_scalar(scenario, "mpc.route_clearance", mpc.route_clearance, 0.0, strict=False)
    _check_scalar(
        scenario,
        "mpc.route_preferred_clearance",
        mpc.route_preferred_clearance,
        mpc.route_clearance,
        strict=False,
    )
    if mpc.corridor_max_regions < 1:
        _fail(
            scenario, "mpc.corridor_max_regions", f"expected >= 1, got {mpc.corridor_max_regions}"
        )
    _check_scalar(
        scenario, "mpc.corridor_region_radius", mpc.corridor_region_radius, 0.0, strict=True
    )
    _check_scalar(scenario, "duration_s", scenario.duration_s, 0.0, strict=True)
    _check_scalar(scenario, "goal_tolerance_m", scenario.goal_tolerance_m, 0.0, strict=False)
    _check_scalar(scenario, "reach_lookahead_s", scenario.reach_lookahead_s, 0.0, strict=True)
    if scenario.seed < 0:
        _fail(scenario, "seed", f"expected a non-negative integer, got {scenario.seed}")
