"""Scenario files: ROS 2 params files with sections wmm_sim, wmm_reference, wmm_controller.

The same file is read by the nodes (``--ros-args --params-file FILE``) and by the headless runner through
:func:`load_scenario`, which checks every name against the schema (typos are errors), every value's type
(strictly: a double must be written 50.0) and range, and applies ``--set node.param=value`` overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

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
    """A scenario path as given, or under the package's config/ directory."""
    p = Path(path)
    if p.is_file():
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
        try:
            doc = yaml.safe_load(src.read_text())
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f" line {mark.line + 1}" if mark else ""
            raise ConfigError(f"{src}:{where} malformed YAML ({getattr(err, 'problem', err)})") from err
        except OSError as err:
            raise ConfigError(f"{src}: cannot read ({err.strerror})") from err
        if not isinstance(doc, dict):
            raise ConfigError(f"{src}: expected a mapping of node sections (wmm_sim, wmm_reference, wmm_controller)")
        for node, section in doc.items():
            canon = node_name(str(node).lstrip("/"))
            if not isinstance(section, dict) or set(section) != {"ros__parameters"} \
                    or not isinstance(section["ros__parameters"], dict):
                raise ConfigError(f"{src}: section {node} must hold exactly one mapping 'ros__parameters'")
            for key, val in flatten(section["ros__parameters"]).items():
                params[canon][key] = _check(canon, key, val, f"{src} [{canon}]", strict=True)
    for item in overrides:
        node, key, val = parse_set(item)
        params[node][key] = _check(node, key, val, "--set", strict=False)
    return Scenario(name=name, path=src, params=params)


def _check(node: str, key: str, val: Any, where: str, strict: bool) -> Any:
    spec = SCHEMAS[node].get(key)
    if spec is None:
        close = [k for k in SCHEMAS[node] if k.split(".")[-1] == key.split(".")[-1] or k.startswith(key)]
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ConfigError(f"{where}: unknown parameter {key!r} for {node}{hint}")
    return coerce(spec, val, where, strict=strict)


def parse_set(item: str) -> tuple[str, str, Any]:
    """'controller.gains.kp=[1.0, 2.0]' → ('wmm_controller', 'gains.kp', [1.0, 2.0]) (value parsed as YAML)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected node.param=value")
    lhs, rhs = item.split("=", 1)
    if "." not in lhs:
        raise ConfigError(f"--set {item!r}: expected node.param=value (node: sim, reference or controller)")
    node, key = lhs.split(".", 1)
    try:
        val = yaml.safe_load(rhs)
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {item!r}: value is not valid YAML") from err
    return node_name(node), key.strip(), _numbers(val)


def _numbers(val: Any) -> Any:
    """YAML 1.1 reads 1e6 as a string; on the command line it means a number."""
    if isinstance(val, list):
        return [_numbers(v) for v in val]
    if isinstance(val, str):
        try:
            return float(val)
        except ValueError:
            return val
    return val
