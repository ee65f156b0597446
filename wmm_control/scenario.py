"""Scenario files: ROS 2 params files with sections wmm_sim, wmm_reference, wmm_controller.

The same file is read by the nodes (``--ros-args --params-file FILE``, after their pre-flight) and by the
headless runner through :func:`load_scenario`; both read it with :mod:`wmm_control.config_loader` (bounded,
typed as ROS 2 types it), then check every name against the schema (typos are errors), every value's type
(a double must be written 50.0) and range. ``--set node.param=value`` overrides follow the same rules.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmm_control.config_loader import parse_value, read_params_file, typed_section, unknown_parameter
from wmm_control.errors import ConfigError
from wmm_control.params import SCHEMAS, coerce, defaults, node_name

__all__ = ["Scenario", "load_scenario", "flatten", "parse_set", "CONFIG_DIR", "resolve_config"]

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"


@dataclass
class Scenario:
    """Flat parameter dicts of the three nodes, plus where they came from."""

    name: str
    path: Path | None
    params: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def sim(self) -> dict[str, Any]:
        """wmm_sim's parameters."""
        return self.params["wmm_sim"]

    @property
    def reference(self) -> dict[str, Any]:
        """wmm_reference's parameters."""
        return self.params["wmm_reference"]

    @property
    def controller(self) -> dict[str, Any]:
        """wmm_controller's parameters."""
        return self.params["wmm_controller"]

    def to_params_file(self) -> dict:
        """The scenario as a ROS 2 params-file document (nested, with ros__parameters)."""
        return {node: {"ros__parameters": nest(p)} for node, p in self.params.items()}


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """{'gains': {'kp': x}} → {'gains.kp': x} (ROS 2's nested-parameter convention)."""
    out: dict[str, Any] = {}
    for key, val in tree.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict):
            out.update(flatten(val, name + "."))
        else:
            out[name] = val
    return out


def nest(flat: dict[str, Any]) -> dict:
    """Inverse of :func:`flatten`."""
    out: dict = {}
    for key, val in flat.items():
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = val
    return out


def resolve_config(path: str | Path) -> Path:
    """A scenario path as given (whatever it names: the loader says what is wrong with it), else the file
    of that name under the package's config/ directory."""
    p = Path(path)
    if os.path.lexists(p):
        return p
    if (CONFIG_DIR / p.name).is_file():
        return CONFIG_DIR / p.name
    raise ConfigError(f"{path}: scenario file not found")


def load_scenario(path: str | Path | None, overrides: list[str] = ()) -> Scenario:
    """Read, check and complete a scenario (defaults for what it leaves out), then apply overrides."""
    params = {node: defaults(node) for node in SCHEMAS}
    name = "defaults"
    src = None
    if path is not None:
        src = resolve_config(path)
        name = src.stem
        pf = read_params_file(src)
        for node, specs in SCHEMAS.items():
            params[node].update(typed_section(pf, node, specs))
    for item in overrides:
        node, key, val = parse_set(item)
        spec = SCHEMAS[node].get(key)
        if spec is None:
            raise unknown_parameter(node, key, SCHEMAS[node], f"--set [{node}]")
        params[node][key] = coerce(spec, val, f"--set [{node}]")
    return Scenario(name=name, path=src, params=params)


def parse_set(item: str) -> tuple[str, str, Any]:
    """'controller.gains.kp=[1.0, 2.0]' → ('wmm_controller', 'gains.kp', [1.0, 2.0]): the value read as in a
    params file (ROS 2's typing: 50 is an integer, 50.0 and 1e6 doubles)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected node.param=value")
    lhs, rhs = item.split("=", 1)
    if "." not in lhs:
        raise ConfigError(f"--set {item!r}: expected node.param=value (node: sim, reference or controller)")
    node, key = lhs.split(".", 1)
    node, key = node_name(node), key.strip()
    return node, key, parse_value(rhs, f"--set [{node}]", key)
