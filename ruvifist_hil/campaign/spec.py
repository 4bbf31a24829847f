"""The campaign file: missions, factors (grids or seeded distributions), samples, seed and the
success criterion, validated on load.

A wrong file raises :class:`CampaignError` with one line naming the key, the value found and
what was expected (as the vehicle YAML does, :mod:`sim.vehicle`). The validated campaign is a
plain, JSON-able :class:`Campaign`; mission and vehicle files are read into it (their text), so
that a worker on another machine needs no file and a rerun months later flies the same mission.

Format (docs/campaigns.md)::

    name: l_shape_envelope
    missions: [l_shape]            # packaged names or files (relative to this file)
    vehicle: my_auv.yaml           # optional, default the shipped RUVIFIST
    samples: 4                     # Monte Carlo samples per grid point (default 1)
    seed: 17
    factors:
      current_speed_mps: [0.0, 0.1, 0.2]          # a list: a grid
      current_direction_deg: {grid: [0, 90, 180, 270]}
      mass: {normal: [1.0, 0.05]}                 # mean, standard deviation
      damping_quadratic: {uniform: [0.8, 1.2]}    # low, high
      fault_thruster: {choice: [0, 3]}            # 0: no fault
      yaw_kp: 70                                  # a constant (any controller parameter)
    success:
      completed: true
      max_cross_track_m: 1.5                      # metric <= limit
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml


class CampaignError(ValueError):
    """A campaign file that cannot describe a campaign; the message says where and why."""


@dataclass(frozen=True)
class FactorKind:
    """What a factor name means: its unit, its nominal value and the values it accepts."""

    doc: str
    nominal: float
    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False

    def check(self, value: float) -> str | None:
        if not math.isfinite(value):
            return f"{value!r} is not a finite number"
        if not self.lo <= value <= self.hi:
            return f"{value:g} is outside {self.lo:g} .. {self.hi:g}"
        if self.integer and value != int(value):
            return f"{value:g} is not a whole number"
        return None


_F = FactorKind
#: Factors other than controller parameters (those are accepted by their name or MAVLink id).
#: Vehicle factors multiply the vehicle YAML's values (1: as in the file); offsets add, m.
VEHICLE_FACTORS: dict[str, FactorKind] = {
    "mass": _F("factor on rigid_body.mass_kg (inertia of the hull, not its weight)", 1.0, 1e-3, 1e3),
    "weight": _F("factor on rigid_body.weight_n", 1.0, 0.0, 1e3),
    "buoyancy": _F("factor on rigid_body.buoyancy_n", 1.0, 0.0, 1e3),
    "inertia": _F("factor on rigid_body.inertia_kg_m2 (all six)", 1.0, 1e-3, 1e3),
    "added_mass": _F("factor on added_mass", 1.0, 0.0, 1e3),
    "damping_linear": _F("factor on damping.linear", 1.0, 0.0, 1e3),
    "damping_quadratic": _F("factor on damping.quadratic", 1.0, 0.0, 1e3),
    "cg_x_m": _F("offset of center_of_gravity_m x, m", 0.0, -1.0, 1.0),
    "cg_y_m": _F("offset of center_of_gravity_m y, m", 0.0, -1.0, 1.0),
    "cg_z_m": _F("offset of center_of_gravity_m z, m", 0.0, -1.0, 1.0),
    "cb_x_m": _F("offset of center_of_buoyancy_m x, m", 0.0, -1.0, 1.0),
    "cb_y_m": _F("offset of center_of_buoyancy_m y, m", 0.0, -1.0, 1.0),
    "cb_z_m": _F("offset of center_of_buoyancy_m z, m", 0.0, -1.0, 1.0),
}
OTHER_FACTORS: dict[str, FactorKind] = {
    "current_speed_mps": _F("horizontal ocean current speed, m/s", 0.0, 0.0, 5.0),
    "current_direction_deg": _F("direction the current flows towards, deg clockwise from north",
                                0.0, -360.0, 720.0),
    "current_down_mps": _F("vertical current, m/s, + down", 0.0, -1.0, 1.0),
    "supply_voltage_v": _F("thruster supply voltage, V (the controller knows it, as with "
                           "thrusters.supply_voltage_v)", math.nan, 10.0, 20.0),
    "fault_thruster": _F("thruster 1..8 whose force is scaled by fault_gain (0: none)", 0.0, 0.0, 8.0,
                         integer=True),
    "fault_gain": _F("force of the faulty thruster as a share of its command (0: dead)", 0.0, 0.0, 1.0),
}
#: Cases of one campaign at most. The sweep process holds the list of cases to fly and a future
#: per chunk (84 million cases: 5 GB and 10 minutes of submitting before the first case flew, in
#: operator trial 7); a million is ~20 CPU-hours of the L-shape and ~2.5 GB of results.
MAX_CASES = 1_000_000
DISTRIBUTIONS = ("uniform", "normal", "choice")
TOP_KEYS = ("name", "missions", "vehicle", "allocation", "t_max_s", "samples", "seed", "factors",
            "success")
#: success keys: ``completed`` and upper limits on these metrics (metrics.json names)
SUCCESS_LIMITS = ("max_cross_track_m", "rms_cross_track_m", "duration_s", "energy_wh",
                  "max_depth_error_m", "max_depth_error_steady_m", "final_position_error_m",
                  "max_roll_deg", "max_pitch_deg")


@dataclass(frozen=True)
class Factor:
    """One varied (or fixed) quantity: ``grid`` values, or a seeded distribution."""

    name: str
    grid: tuple[float, ...] = ()
    dist: str = ""  # "uniform" | "normal" | "choice" ("" for a grid)
    args: tuple[float, ...] = ()

    @property
    def random(self) -> bool:
        return bool(self.dist)


@dataclass(frozen=True)
class Mission:
    name: str  # as written in the campaign (a packaged name or a file name)
    text: str  # the file's content


@dataclass(frozen=True)
class Campaign:
    name: str
    missions: tuple[Mission, ...]
    vehicle_text: str | None
    vehicle_name: str | None
    allocation: str
    t_max_s: float | None
    samples: int
    seed: int
    factors: tuple[Factor, ...]
    success: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "Campaign":
        d = json.loads(text)
        return cls(name=d["name"], missions=tuple(Mission(**m) for m in d["missions"]),
                   vehicle_text=d["vehicle_text"], vehicle_name=d["vehicle_name"],
                   allocation=d["allocation"], t_max_s=d["t_max_s"], samples=d["samples"],
                   seed=d["seed"], success=d["success"],
                   factors=tuple(Factor(f["name"], tuple(f["grid"]), f["dist"], tuple(f["args"]))
                                 for f in d["factors"]))

    @property
    def digest(self) -> str:
        """Identifies the campaign's content (missions and vehicle included): --resume checks it."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    @property
    def grid_factors(self) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors if not f.random)

    @property
    def random_factors(self) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors if f.random)

    @property
    def n_cases(self) -> int:
        n = len(self.missions) * self.samples
        for f in self.grid_factors:
            n *= len(f.grid)
        return n


def factor_kind(name: str) -> tuple[str, FactorKind | None]:
    """(canonical name, kind) of a factor key; a controller parameter's kind is None (its own
    range check applies, :meth:`ruvifist_hil.control.params.ControlParam.check`)."""
    from ruvifist_hil.control.params import BY_ID, BY_NAME

    if name in VEHICLE_FACTORS:
        return name, VEHICLE_FACTORS[name]
    if name in OTHER_FACTORS:
        return name, OTHER_FACTORS[name]
    spec = BY_NAME.get(name) or BY_ID.get(name)
    if spec is None:
        raise CampaignError(
            f"factors: unknown factor {name!r} (known: {', '.join([*OTHER_FACTORS, *VEHICLE_FACTORS])}, "
            f"or a controller parameter such as yaw_kp; see docs/campaigns.md)")
    return spec.name, None


def check_value(name: str, value: float) -> str | None:
    """None if ``value`` is acceptable for factor ``name``, else why not."""
    canonical, kind = factor_kind(name)
    if kind is not None:
        return kind.check(value)
    from ruvifist_hil.control.params import BY_NAME

    return BY_NAME[canonical].check(value)


def _num(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CampaignError(f"{where} is {value!r} ({type(value).__name__}); expected a number")
    value = float(value)
    if not math.isfinite(value):
        raise CampaignError(f"{where} is {value!r}; expected a finite number")
    return value


def _numbers(where: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise CampaignError(f"{where} is {value!r}; expected a list of numbers")
    if n is not None and len(value) != n:
        raise CampaignError(f"{where} has {len(value)} values; expected {n}")
    return tuple(_num(f"{where}[{i}]", v) for i, v in enumerate(value))


def _checked(where: str, name: str, values) -> None:
    for v in values:
        why = check_value(name, v)
        if why:
            raise CampaignError(f"{where}: {why}")


def parse_factor(key: Any, value: Any) -> Factor:
    where = f"factors.{key}"
    if not isinstance(key, str):
        raise CampaignError(f"factors: key {key!r} is not a name")
    name, kind = factor_kind(key)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        f = Factor(name, grid=(_num(where, value),))
        _checked(where, name, f.grid)
        return f
    if isinstance(value, list):
        f = Factor(name, grid=_numbers(where, value))
        _checked(where, name, f.grid)
        return f
    if not isinstance(value, dict) or len(value) != 1:
        raise CampaignError(f"{where} is {value!r}; expected a number, a list (grid), or one of "
                            f"{{grid: [...]}}, {{uniform: [low, high]}}, {{normal: [mean, sd]}}, "
                            f"{{choice: [...]}}")
    (form, args), = value.items()
    if form == "grid":
        f = Factor(name, grid=_numbers(f"{where}.grid", args))
        _checked(f"{where}.grid", name, f.grid)
        return f
    if form not in DISTRIBUTIONS:
        raise CampaignError(f"{where}: unknown form {form!r}; expected grid, {', '.join(DISTRIBUTIONS)}")
    sub = f"{where}.{form}"
    if form == "uniform":
        lo, hi = _numbers(sub, args, 2)
        if not lo < hi:
            raise CampaignError(f"{sub} is {args!r}; expected [low, high] with low < high")
        _checked(sub, name, (lo, hi))
        if kind is not None and kind.integer:
            raise CampaignError(f"{sub}: {name} takes whole numbers; use choice: [...]")
        return Factor(name, dist="uniform", args=(lo, hi))
    if form == "normal":
        mean, sd = _numbers(sub, args, 2)
        if not sd > 0:
            raise CampaignError(f"{sub} is {args!r}; expected [mean, sd] with sd > 0")
        _checked(sub, name, (mean,))
        if kind is not None and kind.integer:
            raise CampaignError(f"{sub}: {name} takes whole numbers; use choice: [...]")
        return Factor(name, dist="normal", args=(mean, sd))
    values = _numbers(sub, args)
    _checked(sub, name, values)
    return Factor(name, dist="choice", args=values)


def _read(where: str, path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{where}: cannot read {path} ({getattr(exc, 'strerror', None) or exc})") from None


def _check_mission(where: str, mission: Mission) -> None:
    """A mission file that the cases cannot fly is the campaign's mistake, said before anything
    runs (not a row per case): parsed and made a path as :func:`.setup.setup_case` does."""
    from .setup import _mission

    try:
        _mission(mission.text, mission.name)
    except ValueError as exc:  # MissionFileError, MissionItemError, an empty path
        why = " ".join(str(exc).split())
        raise CampaignError(f"{where}: {why if mission.name in why else f'{mission.name}: {why}'}") from None


def _check_vehicle(text: str, name: str) -> None:
    """The vehicle YAML read as the cases read it (:func:`.setup._base_vehicle`)."""
    from .setup import _base_vehicle

    try:
        _base_vehicle(text, name)
    except yaml.YAMLError as exc:
        raise CampaignError(f"vehicle: {name}: not valid YAML: {' '.join(str(exc).split())}") from None
    except (ValueError, TypeError, AttributeError) as exc:  # VehicleConfigError; not a mapping
        raise CampaignError(f"vehicle: {' '.join(str(exc).split())}") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML keeps the last of two equal keys without a word (``mass: 1.0`` then ``mass: 2.0``
    flies 2.0): a campaign file with a key given twice is refused instead."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise CampaignError(f"line {key_node.start_mark.line + 1}: key {key!r} is given "
                                    "twice (YAML would keep only the last)")
            seen.add(key)
        return super().construct_mapping(node, deep)


def campaign_from_dict(tree: Any, base_dir: Path = Path("."), source: str = "<campaign>") -> Campaign:
    """Validate a parsed campaign tree (missions and vehicle files relative to ``base_dir``)."""
    try:
        return _campaign(tree, base_dir)
    except CampaignError as exc:
        raise CampaignError(f"{source}: {exc}") from None


def _campaign(tree: Any, base_dir: Path) -> Campaign:
    from ruvifist_hil.mission import plans

    if not isinstance(tree, dict):
        raise CampaignError(f"expected a mapping of keys at the top level, got {type(tree).__name__}")
    for key in tree:
        if key not in TOP_KEYS:
            raise CampaignError(f"unknown key {key!r} (known: {', '.join(TOP_KEYS)})")
    if "missions" not in tree:
        raise CampaignError("missing key 'missions' (a list of mission files or packaged names: "
                            f"{', '.join(plans.NAMES)})")
    names = tree["missions"]
    names = [names] if isinstance(names, str) else names
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise CampaignError(f"'missions' is {tree['missions']!r}; expected a list of mission files")
    missions = []
    for i, name in enumerate(names):
        path = base_dir / name
        if not path.exists() and name in plans.NAMES:
            path = plans.packaged(name)
        if not path.exists():
            raise CampaignError(f"missions[{i}]: {name!r} is neither a file (looked for {path}) nor "
                                f"a packaged mission ({', '.join(plans.NAMES)})")
        mission = Mission(name, _read(f"missions[{i}]", path))
        _check_mission(f"missions[{i}]", mission)
        missions.append(mission)
    if len({m.name for m in missions}) != len(missions):
        raise CampaignError(f"'missions' names a mission twice: {names!r}")
    vehicle_name = tree.get("vehicle")
    vehicle_text = None
    if vehicle_name is not None:
        if not isinstance(vehicle_name, str):
            raise CampaignError(f"'vehicle' is {vehicle_name!r}; expected a vehicle YAML file")
        vehicle_text = _read("vehicle", base_dir / vehicle_name)
        _check_vehicle(vehicle_text, vehicle_name)
    allocation = tree.get("allocation", "bounded")
    if allocation not in ("bounded", "pinv"):
        raise CampaignError(f"'allocation' is {allocation!r}; expected bounded or pinv")
    t_max = tree.get("t_max_s")
    if t_max is not None:
        t_max = _num("'t_max_s'", t_max)
        if not t_max > 0:
            raise CampaignError(f"'t_max_s' is {t_max:g}; expected a positive number of seconds")
    samples = tree.get("samples", 1)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise CampaignError(f"'samples' is {samples!r}; expected a whole number >= 1")
    seed = tree.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(f"'seed' is {seed!r}; expected a whole number >= 0")
    raw = tree.get("factors", {}) or {}
    if not isinstance(raw, dict):
        raise CampaignError(f"'factors' is {raw!r}; expected a mapping of factor names")
    factors = tuple(parse_factor(k, v) for k, v in raw.items())
    if len({f.name for f in factors}) != len(factors):
        raise CampaignError("factors: a controller parameter is given twice (by name and by MAVLink id)")
    if samples > 1 and not any(f.random for f in factors):
        raise CampaignError(f"'samples' is {samples} but no factor is a distribution: every sample "
                            "would be the same case")
    n_cases = len(missions) * samples * math.prod(len(f.grid) for f in factors if not f.random)
    if n_cases > MAX_CASES:
        raise CampaignError(f"the campaign has {n_cases:,} cases ({len(missions)} missions x the "
                            f"grid x {samples} samples); at most {MAX_CASES:,} in one campaign: "
                            "fewer samples or grid values, or several campaign files")
    success = tree.get("success", {"completed": True}) or {}
    if not isinstance(success, dict):
        raise CampaignError(f"'success' is {success!r}; expected a mapping (completed, limits)")
    for key, value in success.items():
        if key == "completed":
            if not isinstance(value, bool):
                raise CampaignError(f"success.completed is {value!r}; expected true or false")
        elif key in SUCCESS_LIMITS:
            if _num(f"success.{key}", value) < 0:  # every metric limited is >= 0 (offline.metrics_of)
                raise CampaignError(f"success.{key} is {value!r}; expected a limit >= 0 (no case "
                                    "could meet it)")
        else:
            raise CampaignError(f"success: unknown key {key!r} (known: completed, "
                                f"{', '.join(SUCCESS_LIMITS)})")
    name = tree.get("name", "campaign")
    if not isinstance(name, str):
        raise CampaignError(f"'name' is {name!r}; expected text")
    return Campaign(name=name, missions=tuple(missions), vehicle_text=vehicle_text,
                    vehicle_name=vehicle_name, allocation=allocation, t_max_s=t_max,
                    samples=samples, seed=seed, factors=factors,
                    success={k: (v if isinstance(v, bool) else float(v)) for k, v in success.items()})


def loads_campaign(text: str, base_dir: Path = Path("."), source: str = "<campaign>") -> Campaign:
    try:
        tree = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader
    except CampaignError as exc:
        raise CampaignError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        first = str(exc).replace("\n", " ")
        raise CampaignError(f"{source}: not valid YAML: {first}") from None
    return campaign_from_dict(tree, base_dir, source)


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign YAML."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"cannot read campaign file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    return loads_campaign(text, path.parent, str(path))
