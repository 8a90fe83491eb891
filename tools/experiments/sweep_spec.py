"""A sweep's declaration (SPEC.toml): which worlds, as changes to a base scenario, and what to run in each.

```toml
name = "corridors"
scenario = "world/scenarios/paper.toml"  # the base world (default: the paper's, from the code's defaults)
experiments = "all"                      # or a list of phases: ["initial", "vacancy"]
trials = 6                               # per group and phase
time_scale = 0.5                         # of the paper's durations
seed = 0

[calibration]                            # `vchain calibrate` in each world
sim_hours = 1.0
repeats = 2
warmup_minutes = 5.0
margins = false                          # also the learners' decision margins (`vchain calibrate --margins`)
margin_repeats = 8

[grid]                                   # every combination of these values
"layout.corridor_width" = [1.7, 1.8, 1.9]
"layout.end_width" = [1.5, 2.5]

[[points]]                               # and/or single worlds, listed
"layout.corridor_width" = 2.0
"avoidance.laser_proximity" = 1.2
```

Fields are named by their dotted TOML paths in the scenario (quoted, or as nested tables). Every world is
checked when the spec is loaded, so a bad value is reported before anything runs.
"""
from __future__ import annotations

import copy
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.errors import InputError
from world.protocol.scenario import Scenario, ScenarioError, from_dict

PHASES = ("initial", "vacancy", "no-vacancy", "swap")


@dataclass(frozen=True)
class Calibration:
    sim_hours: float = 1.0
    repeats: int = 2
    warmup_minutes: float = 5.0
    margins: bool = False
    margin_repeats: int = 8


@dataclass(frozen=True)
class Point:
    index: int
    changes: dict[str, Any]              # dotted scenario path -> value

    @property
    def name(self) -> str:
        """A directory name: the index and each change's last path part with its value."""
        parts = [f"{path.rsplit('.', 1)[-1]}={_text(value)}" for path, value in self.changes.items()]
        return "-".join([f"p{self.index:02d}", *parts]) if parts else f"p{self.index:02d}"


@dataclass(frozen=True)
class SweepSpec:
    name: str
    base: dict                            # the base scenario's TOML table
    base_path: Path | None
    points: tuple[Point, ...]
    experiments: tuple[str, ...] = PHASES
    trials: int = 6
    time_scale: float = 0.5
    seed: int = 0
    calibration: Calibration = field(default_factory=Calibration)

    @property
    def axes(self) -> list[str]:
        """Every dotted path that some point changes, in first-seen order."""
        return list(dict.fromkeys(path for p in self.points for path in p.changes))

    def scenario_table(self, point: Point) -> dict:
        return with_changes(self.base, point.changes)

    def scenario(self, point: Point) -> Scenario:
        return from_dict(self.scenario_table(point))


def _text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def with_changes(table: dict, changes: dict[str, Any]) -> dict:
    """A deep copy of a TOML table with each dotted path set to its value."""
    out = copy.deepcopy(table)
    for path, value in changes.items():
        node = out
        *parents, leaf = path.split(".")
        for name in parents:
            child = node.setdefault(name, {})
            if not isinstance(child, dict):
                raise InputError(f"{path}: {name} is not a table in the scenario")
            node = child
        node[leaf] = value
    return out


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """Nested tables to dotted paths: {"layout": {"corridor_width": x}} and {"layout.corridor_width": x} alike."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, path + "."))
        else:
            out[path] = value
    return out


def load_spec(path: Path) -> SweepSpec:
    """The sweep in a TOML file; InputError (one line, naming the field or the point) when it is not valid."""
    try:
        table = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    try:
        return _spec(table, Path(path).parent)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


_KNOWN = {"name", "scenario", "experiments", "trials", "time_scale", "seed", "calibration", "grid", "points"}


def _spec(table: dict, here: Path) -> SweepSpec:
    unknown = sorted(set(table) - _KNOWN)
    if unknown:
        raise InputError(f"unknown field {unknown[0]!r} (known: {', '.join(sorted(_KNOWN))})")
    base_path, base = _base(table.get("scenario"), here)
    points = _points(table.get("grid", {}), table.get("points", []))
    spec = SweepSpec(name=_string(table, "name", "sweep"), base=base, base_path=base_path, points=points,
                     experiments=_experiments(table.get("experiments", "all")),
                     trials=_number(table, "trials", 6, int, 1), time_scale=_number(table, "time_scale", 0.5, float,
                                                                                    1e-9, 10.0),
                     seed=_number(table, "seed", 0, int), calibration=_calibration(table.get("calibration", {})))
    for point in spec.points:
        try:
            spec.scenario(point)
        except (ScenarioError, InputError) as exc:
            raise InputError(f"point {point.name}: {exc}") from None
    return spec


def _base(name, here: Path) -> tuple[Path | None, dict]:
    if name is None:
        return None, {}
    if not isinstance(name, str):
        raise InputError("scenario: expected a path to a scenario TOML file")
    path = Path(name) if Path(name).is_absolute() or Path(name).exists() else here / name
    try:
        return path, tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"scenario: {path}: {exc}") from None


def _points(grid: dict, listed: list) -> tuple[Point, ...]:
    if not isinstance(grid, dict) or not isinstance(listed, list):
        raise InputError("grid must be a table and points a list of tables ([[points]])")
    axes = _flatten(grid)
    for path, values in axes.items():
        if not isinstance(values, list) or not values:
            raise InputError(f"grid.{path}: expected a non-empty list of values")
    changes = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())] if axes else []
    for i, entry in enumerate(listed):
        if not isinstance(entry, dict) or not entry:
            raise InputError(f"points[{i}]: expected a table of scenario paths and values")
        changes.append(_flatten(entry))
    if not changes:
        raise InputError("no worlds: give a [grid] or [[points]]")
    return tuple(Point(i, c) for i, c in enumerate(changes))


def _experiments(value) -> tuple[str, ...]:
    names = list(PHASES) if value == "all" else value
    if not isinstance(names, list) or not names or any(n not in PHASES for n in names):
        raise InputError(f"experiments: expected \"all\" or a list of {', '.join(PHASES)}; got {value!r}")
    # a phase starts from the Q-tables of the one before it, so the phases run in order and the earlier ones too
    last = max(PHASES.index(n) for n in names)
    needed = {"vacancy": {"initial"}, "no-vacancy": {"initial"}, "swap": {"initial", "vacancy"}}
    chosen = set(names) | set().union(*(needed.get(n, set()) for n in names))
    return tuple(p for p in PHASES[:last + 1] if p in chosen)


def _calibration(table) -> Calibration:
    known = {"sim_hours", "repeats", "warmup_minutes", "margins", "margin_repeats"}
    if not isinstance(table, dict) or set(table) - known:
        raise InputError(f"calibration: expected a table of {', '.join(sorted(known))}")
    if not isinstance(table.get("margins", False), bool):
        raise InputError(f"calibration.margins: expected true or false, got {table['margins']!r}")
    return Calibration(sim_hours=_number(table, "sim_hours", 1.0, float, 1e-6, 100.0, "calibration."),
                       repeats=_number(table, "repeats", 2, int, 1, where="calibration."),
                       warmup_minutes=_number(table, "warmup_minutes", 5.0, float, 0.0, where="calibration."),
                       margins=table.get("margins", False),
                       margin_repeats=_number(table, "margin_repeats", 8, int, 1, where="calibration."))


def _string(table: dict, key: str, default: str) -> str:
    value = table.get(key, default)
    if not isinstance(value, str) or not value:
        raise InputError(f"{key}: expected a name")
    return value


def _number(table: dict, key: str, default, kind, low=-math.inf, high=math.inf, where: str = ""):
    value = table.get(key, default)
    ok = isinstance(value, int) if kind is int else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not low <= value <= high:
        raise InputError(f"{where}{key}: expected {'a whole number' if kind is int else 'a number'} "
                         f"in [{low:g}, {high:g}], got {value!r}")
    return kind(value)
