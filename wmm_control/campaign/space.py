"""What a campaign varies: ``--vary`` specifications, the design of a sweep (grid or Latin hypercube), and
applying one point of it to a scenario.

A specification is ``node.param=RANGE`` where node is ``sim``, ``reference`` or ``controller`` (or the full
node name), param a parameter of that node's schema (:mod:`wmm_control.params`), optionally with an element:
``param[i]`` (one element of a list) or ``param[*]`` (every element of it, one value); RANGE is

- ``LOW:HIGH`` — a continuous range (integers for an integer parameter), ``LOW:HIGH:log`` log-uniform;
- ``A,B,C`` — a set of values, read as in a params file (``-0.2,0.2`` doubles, ``true,false`` booleans).

Examples: ``sim.payload.mass=0.0:2.0``, ``reference.omega=-0.2,0.2`` (the direction of the circle),
``sim.q0[0]=1.8:2.2`` (an offset of the start), ``controller.gains.kp[*]=10.0:200.0:log``.

A point of the design is a tuple of :class:`Assignment` (picklable: workers get them), applied to a freshly
loaded scenario by :func:`apply_assignments`, which coerces every value through the schema as a params file would.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import qmc

from wmm_control.config_loader import parse_value, unknown_parameter
from wmm_control.errors import ConfigError
from wmm_control.params import FLOAT, FLOATS, INT, SCHEMAS, coerce, node_name
from wmm_control.scenario import Scenario

__all__ = ["Dimension", "Assignment", "parse_vary", "grid_design", "sample_design", "apply_assignments",
           "ALL_ELEMENTS"]

ALL_ELEMENTS = -1  # index of ``param[*]``
_SPEC = re.compile(r"^\s*([A-Za-z_]\w*)\.([A-Za-z_][\w.]*?)(?:\[(\d+|\*)\])?\s*=\s*(.+?)\s*$")
_SHORT = {"wmm_sim": "sim", "wmm_reference": "reference", "wmm_controller": "controller"}


@dataclass(frozen=True)
class Dimension:
    """One varied quantity: ``node``/``key`` (schema names), ``index`` (None: the parameter itself,
    ALL_ELEMENTS: every element of a list, i: element i), a range ``low``..``high`` (``log``: log-uniform) or a
    set of ``choices``; ``integer`` for an integer parameter."""

    node: str
    key: str
    index: int | None
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()
    integer: bool = False

    @property
    def label(self) -> str:
        """The column name in results.csv: ``sim.payload.mass``, ``controller.gains.kp[*]``, ``sim.q0[0]``."""
        element = "" if self.index is None else "[*]" if self.index == ALL_ELEMENTS else f"[{self.index}]"
        return f"{_SHORT[self.node]}.{self.key}{element}"

    def value(self, u: float) -> Any:
        """The value at the unit coordinate u ∈ [0, 1) (a sample) or a choice."""
        if self.choices:
            return self.choices[min(int(u * len(self.choices)), len(self.choices) - 1)]
        if self.log:
            x = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            x = self.low + u * (self.high - self.low)
        return int(round(x)) if self.integer else float(x)

    def grid(self, k: int) -> list:
        """k values from low to high inclusive (geometric for log), or every choice."""
        if self.choices:
            return list(self.choices)
        if k < 2:
            raise ConfigError(f"--grid {k}: expected at least 2 points per range")
        xs = np.geomspace(self.low, self.high, k) if self.log else np.linspace(self.low, self.high, k)
        return sorted({int(round(x)) for x in xs}) if self.integer else [float(x) for x in xs]


@dataclass(frozen=True)
class Assignment:
    """Set ``node``/``key`` (element ``index``, as in :class:`Dimension`) to ``value``."""

    node: str
    key: str
    index: int | None
    value: Any


def _number(text: str, where: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: {text!r} is not a finite number")
    return x


def parse_vary(spec: str, base: Scenario) -> Dimension:
    """One ``--vary`` specification, checked against the schema and the base scenario's list lengths."""
    where = f"--vary {spec!r}"
    m = _SPEC.match(spec)
    if not m:
        raise ConfigError(f"{where}: expected node.param=LOW:HIGH[:log] or node.param=A,B,... "
                          "(node.param[i] or node.param[*] for list elements)")
    node_text, key, element, rng = m.groups()
    node = node_name(node_text)
    spec_ = SCHEMAS[node].get(key)
    if spec_ is None:
        raise unknown_parameter(node, key, SCHEMAS[node], f"--vary [{node}]")
    index = None if element is None else ALL_ELEMENTS if element == "*" else int(element)
    if index is None and spec_.type not in (FLOAT, INT) and ":" in rng:
        raise ConfigError(f"{where}: {key} is a {spec_.type}: a range needs a number (or an element [i] of a list)")
    if index is not None:
        if spec_.type != FLOATS:
            raise ConfigError(f"{where}: {key} is a {spec_.type}, not a list of doubles: no element to vary")
        n = len(base.params[node][key])
        if n == 0:
            raise ConfigError(f"{where}: {key} is empty in the base scenario: write the list in the config first")
        if index != ALL_ELEMENTS and index >= n:
            raise ConfigError(f"{where}: {key} has {n} elements, no element {index}")
    integer = spec_.type == INT and index is None
    if ":" in rng:
        parts = rng.split(":")
        log = len(parts) == 3 and parts[2].strip() == "log"
        if len(parts) not in (2, 3) or (len(parts) == 3 and not log):
            raise ConfigError(f"{where}: expected LOW:HIGH or LOW:HIGH:log")
        low, high = _number(parts[0], where), _number(parts[1], where)
        if not low < high:
            raise ConfigError(f"{where}: expected LOW < HIGH, got {low:g} and {high:g}")
        if log and not low > 0:
            raise ConfigError(f"{where}: a log range needs LOW > 0, got {low:g}")
        dim = Dimension(node, key, index, low, high, log, integer=integer)
        for x in (low, high):  # both ends must be admissible values of the parameter
            _check_value(dim, int(round(x)) if integer else float(x), base)
        return dim
    choices = tuple(_choice(text, spec_, index, where) for text in rng.split(","))
    if len(set(map(repr, choices))) != len(choices):
        raise ConfigError(f"{where}: a value is given twice")
    dim = Dimension(node, key, index, choices=choices)
    for value in choices:
        _check_value(dim, value, base)
    return dim


def _choice(text: str, spec, index: int | None, where: str) -> Any:
    value = parse_value(text.strip(), f"--vary [{spec.name}]", spec.name)
    if index is not None and isinstance(value, int) and not isinstance(value, bool):
        raise ConfigError(f"{where}: {value} is an integer; {spec.name} holds doubles (write {value}.0)")
    return value


def _check_value(dim: Dimension, value: Any, base: Scenario) -> None:
    """Refuse a value the parameter's schema refuses (type, range), before anything runs."""
    scn = Scenario(base.name, base.path, {n: dict(p) for n, p in base.params.items()})
    apply_assignments(scn, (Assignment(dim.node, dim.key, dim.index, value),), where=f"--vary {dim.label}")


def apply_assignments(scn: Scenario, assignments, where: str = "campaign") -> Scenario:
    """Set every assignment on ``scn`` (in place; returns it), each value coerced by the schema."""
    for a in assignments:
        spec = SCHEMAS[a.node][a.key]
        current = scn.params[a.node][a.key]
        if a.index is None:
            value = a.value
        elif a.index == ALL_ELEMENTS:
            value = [a.value] * len(current)
        else:
            value = list(current)
            value[a.index] = a.value
        scn.params[a.node][a.key] = coerce(spec, value, f"{where} [{a.node}]")
    return scn


def _point(dims: list[Dimension], values) -> tuple[Assignment, ...]:
    return tuple(Assignment(d.node, d.key, d.index, v) for d, v in zip(dims, values))


def grid_design(dims: list[Dimension], k: int) -> list[tuple[Assignment, ...]]:
    """Every combination of k values per range (and every choice), the last dimension varying fastest."""
    return [_point(dims, values) for values in itertools.product(*(d.grid(k) for d in dims))]


def sample_design(dims: list[Dimension], n: int, seed: int) -> list[tuple[Assignment, ...]]:
    """n points of a Latin hypercube over all dimensions (a choice takes the stratum its coordinate falls in),
    drawn from ``seed`` (scipy.stats.qmc): the same seed gives the same points."""
    if n < 1:
        raise ConfigError(f"--samples {n}: expected at least 1")
    u = qmc.LatinHypercube(d=len(dims), rng=np.random.default_rng(seed)).random(n)
    return [_point(dims, [d.value(float(x)) for d, x in zip(dims, row)]) for row in u]
