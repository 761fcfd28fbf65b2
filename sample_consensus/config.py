"""
Experiment configuration: one ROS 2 parameter file feeds the CLI, the simulator and the nodes.

The file has the layout ``--params-file`` expects::

    /**:
      ros__parameters:
        agents: 6
        ...

Every key is checked here, once, whether it comes from the file, the command line or a node's
parameters; a bad value raises InputError naming the key, the value and the rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .design import Region
from .errors import InputError, brief
from .models import MODELS, model_matrices
from .topology import load_topology_file
from .yamlfile import read_yaml


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment: the team, the region, the schedule's length and seed, the initial spread."""

    agents: int
    dimensions: int
    hmax: float              # s, longest sampling interval (exclusive)
    lambda_min: float        # lower end of the certified Laplacian spectrum
    lambda_max: float        # upper end
    switch_every: int        # samples between topology switches
    steps: int               # sampling intervals; states are sampled steps + 1 times
    seed: int
    topology_file: str = ""  # YAML list of topologies; empty: random topologies in the region
    initial_position_spread: float = 1.0   # m, positions uniform in [-spread, spread]
    initial_velocity_spread: float = 1.0   # m/s
    tolerance: float = 0.0   # stop once the disagreement is below this (0: run every step)
    gain: tuple = ()         # K row by row (m x n); empty: Algorithm 1's design (or a synthesis)
    model: str = "double_integrator"   # per-axis dynamics, see models.py
    damping: float = 0.5     # 1/s, damped_double_integrator
    time_constant: float = 0.5  # s, vehicle actuator lag
    A: tuple = ()            # custom model: A row by row (n x n)
    B: tuple = ()            # custom model: B row by row (n x m)
    transform: (
        tuple
    ) = ()  # T row by row (n x n), the certificate's coordinates; empty: Algorithm 1's
    h_min: float = 0.0       # s, shortest sampling interval (intervals are in [h_min, hmax))
    #: s, the delay before u_k acts, per sample: () none, (tau,) constant, (low, high) uniform
    input_delay: tuple = ()
    base_dir: str = field(default="", compare=False)  # resolves a relative topology_file

    @property
    def double_integrator(self) -> bool:
        return self.model == "double_integrator"

    def system(self):
        """Return (A, B) of the model, checked."""
        a = np.array(self.A).reshape(_square(len(self.A)), -1) if self.A else None
        b = np.array(self.B).reshape(a.shape[0], -1) if self.B and a is not None else None
        return model_matrices(self.model, self.damping, self.time_constant, a, b)

    @property
    def region(self) -> Region:
        return Region(self.hmax, self.lambda_min, self.lambda_max)

    @property
    def delay_bounds(self) -> tuple[float, float]:
        """Return the smallest and largest input delay, s ((0, 0) without a delay)."""
        if not self.input_delay:
            return 0.0, 0.0
        return self.input_delay[0], self.input_delay[-1]

    @property
    def delayed(self) -> bool:
        return self.delay_bounds[1] > 0

    def topology_path(self) -> Path | None:
        if not self.topology_file:
            return None
        path = Path(self.topology_file)
        if not path.is_absolute() and self.base_dir:
            path = Path(self.base_dir) / path
        return path

    def topologies_from_file(self) -> np.ndarray | None:
        path = self.topology_path()
        return None if path is None else load_topology_file(path, self.agents, self.region)

    def parameters(self) -> dict[str, Any]:
        """Return the config as ROS parameter values (the topology file as an absolute path)."""
        values = {key: getattr(self, key) for key in KEYS}
        for key in ("gain", "A", "B", "transform", "input_delay"):
            values[key] = [float(v) for v in getattr(self, key)]
        path = self.topology_path()
        values["topology_file"] = str(path.resolve()) if path else ""
        return values

    def ros_parameters(self) -> dict[str, Any]:
        """``parameters`` without the empty lists, which a ROS parameter cannot hold."""
        return {k: v for k, v in self.parameters().items() if not (isinstance(v, list) and not v)}

    def replace(self, **changes) -> "ExperimentConfig":
        return from_mapping({**self.parameters(), **changes}, self.base_dir)


REQUIRED = (
    "agents",
    "dimensions",
    "hmax",
    "lambda_min",
    "lambda_max",
    "switch_every",
    "steps",
    "seed",
)
OPTIONAL = (
    "topology_file",
    "initial_position_spread",
    "initial_velocity_spread",
    "tolerance",
    "gain",
    "model",
    "damping",
    "time_constant",
    "A",
    "B",
    "transform",
    "h_min",
    "input_delay",
)
MATRICES = ("gain", "A", "B", "transform")
#: Largest team: a topology is an N x N matrix whose spectrum is checked at every switch.
MAX_AGENTS = 2000
#: Largest trajectory, (steps + 1) x agents x dimensions positions (400 MB as float64), so that
#: a run's or a simulation's arrays fit in memory.
MAX_TRAJECTORY_VALUES = 50_000_000
#: s, longest run, steps x hmax (about 3 years): its instants, whole nanoseconds, are stamped as
#: builtin_interfaces/Time, whose int32 seconds end in 2038.
MAX_RUN_SECONDS = 1e8
#: m and m/s, the widest initial spreads: a velocity at it for MAX_RUN_SECONDS moves 1e58 m, far
#: below the 1e100 a state message may carry (dynamics.MAX_STATE_MAGNITUDE).
MAX_INITIAL_SPREAD = 1e50
KEYS = REQUIRED + OPTIONAL


def _integer(key: str, value: Any, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{key}: must be an integer (got {brief(value)})")
    if value < low or (high is not None and value > high):
        rule = f">= {low}" if high is None else f"in {low}..{high}"
        raise InputError(f"{key}: must be {rule} (got {value})")
    return int(value)


def _real(key: str, value: Any, low: float | None = None, strict: bool = False,
          high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{key}: must be a number (got {brief(value)})")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{key}: must be finite (got {value})")
    if low is not None and (value <= low if strict else value < low):
        raise InputError(f"{key}: must be {'>' if strict else '>='} {low} (got {value})")
    if high is not None and value > high:
        raise InputError(f"{key}: must be <= {high:g} (got {value:g})")
    return value


def _spread(values: Mapping, key: str) -> float:
    """Return an initial spread, m or m/s: 1 unless given."""
    return _real(key, values.get(key, 1.0), 0.0, high=MAX_INITIAL_SPREAD)


def _input_delay(value: Any) -> tuple:
    """Check a number, or [low, high] drawn uniformly per sample; () or [] for none."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        value = [value]
    # any sequence: a ROS parameter file's double array may arrive as an array.array
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) > 2:
        raise InputError(
            f"input_delay: must be a number of seconds or [low, high] (got {brief(value)})"
        )
    bounds = tuple(_real(f"input_delay[{i}]", v, 0.0) for i, v in enumerate(value))
    if len(bounds) == 2 and bounds[0] > bounds[1]:
        raise InputError(f"input_delay: low must be <= high (got {list(bounds)})")
    return bounds


def from_mapping(values: Mapping[str, Any], base_dir: str | Path = "") -> ExperimentConfig:
    """Validate a flat mapping of parameters into an ExperimentConfig."""
    if not isinstance(values, Mapping):
        raise InputError("config: ros__parameters must be a mapping of keys to values")
    unknown = sorted(set(values) - set(KEYS))
    if unknown:
        raise InputError(f"{unknown[0]}: unknown key (known: {', '.join(KEYS)})")
    missing = [key for key in REQUIRED if key not in values]
    if missing:
        raise InputError(f"{missing[0]}: required key is missing")
    matrices = {}
    for key in MATRICES:
        value = values.get(key, ())
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise InputError(f"{key}: must be a list of numbers, row by row (got {brief(value)})")
        matrices[key] = tuple(_real(f"{key}[{i}]", v) for i, v in enumerate(value))
    model = values.get("model", "double_integrator")
    if model not in MODELS:
        raise InputError(f"model: must be one of {', '.join(MODELS)} (got {brief(model)})")
    if model == "double_integrator" and len(matrices["gain"]) not in (0, 2):
        raise InputError(
            "gain: must be empty or [k_position, k_velocity] "
            f"(got {brief(list(matrices['gain']))})"
        )
    if model == "custom" and not (matrices["A"] and matrices["B"]):
        raise InputError("A, B: the custom model needs both, row by row")
    if matrices["A"] and _square(len(matrices["A"])) ** 2 != len(matrices["A"]):
        raise InputError(f"A: must have n x n entries (got {len(matrices['A'])})")
    if matrices["B"] and matrices["A"] and len(matrices["B"]) % _square(len(matrices["A"])):
        raise InputError(
            f"B: must have n x m entries for n = {_square(len(matrices['A']))} (got "
            f"{len(matrices['B'])})"
        )
    topology_file = values.get("topology_file", "")
    if not isinstance(topology_file, str):
        raise InputError(f"topology_file: must be a path string (got {brief(topology_file)})")
    config = ExperimentConfig(
        agents=_integer("agents", values["agents"], 2),
        dimensions=_integer("dimensions", values["dimensions"], 1, 3),
        hmax=_real("hmax", values["hmax"], 0.0, strict=True),
        lambda_min=_real("lambda_min", values["lambda_min"], 0.0, strict=True),
        lambda_max=_real("lambda_max", values["lambda_max"], 0.0, strict=True),
        switch_every=_integer("switch_every", values["switch_every"], 1),
        steps=_integer("steps", values["steps"], 1),
        seed=_integer("seed", values["seed"], 0, 2**63 - 1),
        topology_file=topology_file,
        initial_position_spread=_spread(values, "initial_position_spread"),
        initial_velocity_spread=_spread(values, "initial_velocity_spread"),
        tolerance=_real("tolerance", values.get("tolerance", 0.0), 0.0),
        model=model,
        damping=_real("damping", values.get("damping", 0.5)),
        time_constant=_real("time_constant", values.get("time_constant", 0.5), 0.0, strict=True),
        h_min=_real("h_min", values.get("h_min", 0.0), 0.0),
        input_delay=_input_delay(values.get("input_delay", ())),
        base_dir=str(base_dir),
        **matrices,
    )
    Region(config.hmax, config.lambda_min, config.lambda_max)  # raises if the interval is inverted
    if config.agents > MAX_AGENTS:
        raise InputError(f"agents: at most {MAX_AGENTS} (got {config.agents}): each topology is "
                         "an N x N matrix whose spectrum is checked")
    values = (config.steps + 1) * config.agents * config.dimensions
    if values > MAX_TRAJECTORY_VALUES:
        raise InputError(
            f"steps: (steps + 1) x agents x dimensions = {values:.3g} positions, more than the "
            f"{MAX_TRAJECTORY_VALUES:.0e} a trajectory may hold; fewer steps or agents"
        )
    if config.steps * config.hmax > MAX_RUN_SECONDS:
        raise InputError(
            f"steps x hmax: at most {MAX_RUN_SECONDS:.0e} s, so that every instant of the run "
            f"has a ROS time stamp (got {config.steps} x {config.hmax} s)"
        )
    if config.hmax * 1e9 < 2:
        raise InputError(
            "hmax: must be at least 2 ns so that (0, hmax) holds a whole nanosecond (got "
            f"{config.hmax})"
        )
    if round(config.h_min * 1e9) + 1 >= round(config.hmax * 1e9):
        raise InputError(
            f"h_min: must be below hmax = {config.hmax} s by more than 1 ns (got {config.h_min})"
        )
    if config.delay_bounds[1] > config.h_min:
        raise InputError(
            f"input_delay: at most h_min = {config.h_min} s, or a sample could come before the "
            f"previous input was applied (got {list(config.input_delay)}; set h_min)"
        )
    return config


def from_published(parameters: Mapping[str, Any]) -> ExperimentConfig:
    """Rebuild the config a supervisor published (``parameters()`` as JSON)."""
    return from_mapping(
        {key: value for key, value in parameters.items() if value != [] and value != ""}
    )


def parse_agent_ids(text: str, flag: str, agents: int | None = None) -> list[int]:
    """Parse '0,2,5' into agent ids, each once (and below ``agents`` if given)."""
    try:
        ids = [int(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"{flag}: must be comma-separated integers (got {brief(text)})") from None
    if len(set(ids)) != len(ids):
        raise InputError(f"{flag}: each agent once (got {brief(text)})")
    if agents is not None and (min(ids) < 0 or max(ids) >= agents):
        raise InputError(f"{flag}: ids must be in 0..{agents - 1} (got {brief(text)})")
    return ids


def _square(count: int) -> int:
    return int(round(math.sqrt(count)))


def parameter_section(document: Any, source: str) -> Mapping[str, Any]:
    """Return the ``/**: ros__parameters:`` mapping of a parameter file."""
    if not isinstance(document, dict) or "/**" not in document:
        raise InputError(f"{source}: must be a ROS 2 parameter file with a '/**' section")
    section = document["/**"]
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise InputError(f"{source}: '/**' must hold a 'ros__parameters' mapping")
    return section["ros__parameters"]


def load_config(path: str | Path, **overrides: Any) -> ExperimentConfig:
    """Read and validate a parameter file; ``overrides`` (not None) replace its values."""
    path = Path(path)
    values = dict(parameter_section(read_yaml(path, "config"), str(path)))
    values.update({key: value for key, value in overrides.items() if value is not None})
    return from_mapping(values, path.parent)
