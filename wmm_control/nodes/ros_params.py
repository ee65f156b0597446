"""The parameter schema of :mod:`wmm_control.params` as ROS 2 parameters: declared with descriptors,
validated before a change is accepted, handed to the node as one flat dict.

- Every :class:`~wmm_control.params.ParamSpec` becomes a typed parameter with its description, its range
  (``floating_point_range`` / ``integer_range`` for scalars; for lists and choices the range is spelled out
  in ``additional_constraints`` and checked here), and ``read_only`` when it is not live, so that
  ``ros2 param set`` of e.g. ``rate_hz`` is refused by rclpy itself ("read-only"); rclpy's own ``use_sim_time``
  is made read-only too (:func:`~wmm_control.nodes.rclpy_compat.mark_use_sim_time_read_only`).
- Values come from ``--params-file`` / ``-p`` overrides; a wrong type in a file is a
  :class:`~wmm_control.errors.ConfigError` naming the parameter (a double must be written 50.0).
- rclpy infers the type of an empty list as a byte array; empty-list defaults are therefore declared by
  type and set afterwards, and a pre-set callback turns an empty list of any array type (what
  ``ros2 param set x "[]"`` sends) into the declared type, and integers into doubles where a double is
  declared (``ros2 param set /wmm_controller nn.kn 2``).
- :class:`LiveParams` runs the node's own validation on the complete candidate parameter set (all or
  nothing) and answers ``SetParametersResult(successful, reason)``; the node decides when to apply.
"""

from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from wmm_control.errors import ConfigError
from wmm_control.nodes import rclpy_compat
from wmm_control.params import BOOL, FLOAT, FLOATS, INT, STR, STRS, ParamSpec, coerce

__all__ = ["LiveParams", "descriptor", "to_overrides", "default_use_sim_time", "PARAM_TYPES"]

#: schema type → rclpy parameter type
PARAM_TYPES = {BOOL: Parameter.Type.BOOL, INT: Parameter.Type.INTEGER, FLOAT: Parameter.Type.DOUBLE,
               STR: Parameter.Type.STRING, FLOATS: Parameter.Type.DOUBLE_ARRAY, STRS: Parameter.Type.STRING_ARRAY}
_ARRAY_TYPES = {Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY,
                Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY}
_RCLPY_PARAMS = {"use_sim_time", "start_type_description_service"}  # rclpy's own, not in the schema
_TYPE_WORDS = {BOOL: "a bool", INT: "an integer", FLOAT: "a double (written with a decimal point: 50.0)",
               STR: "a string", FLOATS: "a list of doubles (written 50.0)", STRS: "a list of strings"}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of one spec: type, description, range, read-only unless live."""
    d = ParameterDescriptor(name=spec.name, type=int(PARAM_TYPES[spec.type].value), description=spec.description,
                            read_only=not spec.live)
    bounded = spec.lo is not None or spec.hi is not None
    lo = -float("inf") if spec.lo is None else spec.lo
    hi = float("inf") if spec.hi is None else spec.hi
    notes = []
    if spec.type == FLOAT and bounded:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif spec.type == INT and bounded:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(min(hi, 2**63 - 1)), step=0)]
    elif spec.type == FLOATS and bounded:
        notes.append(f"every entry in {'(' if spec.lo_open else '['}{lo}, {hi}]")
    if spec.lo_open and spec.type == FLOAT:
        notes.append(f"> {lo} ({lo} excluded)")  # (a FloatingPointRange is closed: the node refuses lo itself)
    if spec.choices:
        notes.append(f"one of: {', '.join(spec.choices)}")
    if not spec.live:
        notes.append("fixed at start-up")
    d.additional_constraints = "; ".join(notes)
    return d


def to_overrides(values: dict[str, Any]) -> list[Parameter]:
    """A flat parameter dict (e.g. a Scenario section) as rclpy overrides, typed even when a list is empty."""
    out = []
    for name, val in values.items():
        if isinstance(val, (list, tuple)) and not val:
            continue  # an empty list cannot be typed as an override: the declaration's default applies
        if isinstance(val, (list, tuple)) and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  for x in val):
            out.append(Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in val]))
        else:
            out.append(Parameter(name, value=list(val) if isinstance(val, tuple) else val))
    return out


def default_use_sim_time(node: Node) -> None:
    """Make ``use_sim_time`` true unless the user gave it (``-p use_sim_time:=false`` still wins)."""
    if "use_sim_time" not in rclpy_compat.parameter_overrides(node):
        node.set_parameters([Parameter("use_sim_time", value=True)])


class LiveParams:
    """Declares one node's schema and validates every later change against it.

    Parameters
    ----------
    node:
        The rclpy node.
    specs:
        Its schema (``SCHEMAS[node_name]``).
    validate:
        ``validate(candidate, changed) -> None``: the node's own checks of the complete candidate set
        (``changed`` = names being set); raises ConfigError with the reason to refuse.
    on_accepted:
        ``on_accepted(values, changed)``, called after rclpy stored an accepted change.
    """

    def __init__(self, node: Node, specs: dict[str, ParamSpec], *,
                 validate: Callable[[dict[str, Any], set[str]], None],
                 on_accepted: Callable[[dict[str, Any], set[str]], None] | None = None):
        self._node = node
        self._specs = specs
        self._validate = validate
        self._on_accepted = on_accepted
        self.values: dict[str, Any] = self._declare()
        self._refuse_unknown_overrides()
        self._candidate: dict[str, Any] | None = None
        # after default_use_sim_time: from here on rclpy refuses every set of use_sim_time ("read-only")
        rclpy_compat.mark_use_sim_time_read_only(node)
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    # -- declaration ------------------------------------------------------------------------------------
    def _declare(self) -> dict[str, Any]:
        node, values = self._node, {}
        for name, spec in self._specs.items():
            desc = descriptor(spec)
            # Declared writable, made read-only afterwards: an empty-list default must be set after declaring.
            writable = descriptor(spec)
            writable.read_only = False
            ptype = PARAM_TYPES[spec.type]
            try:
                if isinstance(spec.default, list) and not spec.default:
                    param = node.declare_parameter(name, ptype, writable)
                else:
                    param = node.declare_parameter(name, spec.default, writable)
            except InvalidParameterTypeException as err:
                raise ConfigError(f"{name}: expected {_TYPE_WORDS[spec.type]} ({err})") from err
            except InvalidParameterValueException as err:
                raise ConfigError(f"{name}: {err}") from err
            if param.type_ == Parameter.Type.NOT_SET:  # an empty list (file or default): type it
                node.set_parameters([Parameter(name, ptype, [])])
                param = node.get_parameter(name)
            if not spec.live:
                node.set_descriptor(name, desc)
            values[name] = coerce(spec, _plain(param.value), "params file / -p")
        return values

    def _refuse_unknown_overrides(self) -> None:
        """A parameter given to this node (params file section, -p) that it does not have is a typo: refused
        at start-up (ConfigError naming it and the closest known names), never silently ignored."""
        import difflib

        given = rclpy_compat.parameter_overrides(self._node)  # params files, -p, the constructor
        unknown = sorted(n for n in given if n not in self._specs and n not in _RCLPY_PARAMS
                         and not n.startswith("qos_overrides."))
        if unknown:
            hints = []
            for n in unknown:
                close = difflib.get_close_matches(n, list(self._specs), n=2)
                hints.append(f"{n}" + (f" (did you mean {' or '.join(close)}?)" if close else ""))
            raise ConfigError(f"unknown parameter(s): {', '.join(hints)}")

    # -- set callbacks -----------------------------------------------------------------------------------
    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        out = []
        for prm in params:
            spec = self._specs.get(prm.name)
            if spec is not None:
                want = PARAM_TYPES[spec.type]
                if prm.type_ in _ARRAY_TYPES and want in _ARRAY_TYPES and not len(prm.value):
                    prm = Parameter(prm.name, want, [])
                elif want == Parameter.Type.DOUBLE and prm.type_ == Parameter.Type.INTEGER:
                    prm = Parameter(prm.name, want, float(prm.value))
                elif want == Parameter.Type.DOUBLE_ARRAY and prm.type_ == Parameter.Type.INTEGER_ARRAY:
                    prm = Parameter(prm.name, want, [float(x) for x in prm.value])
            out.append(prm)
        return out

    def candidate(self, params: list[Parameter]) -> tuple[dict[str, Any], set[str]]:
        """The complete parameter set after ``params``, type- and range-checked (ConfigError otherwise)."""
        cand = dict(self.values)
        changed = set()
        for prm in params:
            spec = self._specs.get(prm.name)
            if spec is None:
                continue  # use_sim_time and other rclpy parameters
            if prm.type_ == Parameter.Type.NOT_SET:
                raise ConfigError(f"{prm.name}: cannot be undeclared")
            cand[prm.name] = coerce(spec, _plain(prm.value), "set")
            changed.add(prm.name)
        return cand, changed

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        try:
            cand, changed = self.candidate(params)
            if changed:
                self._validate(cand, changed)
        except ConfigError as err:
            self._candidate = None
            self._node.get_logger().warning(f"parameter change refused: {err}")
            return SetParametersResult(successful=False, reason=str(err))
        self._candidate = (cand, changed) if changed else None
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if self._candidate is None:
            return
        cand, changed = self._candidate
        self._candidate = None
        self.values = cand
        self._node.get_logger().info(f"parameters accepted: {', '.join(sorted(changed))}")
        if self._on_accepted is not None:
            self._on_accepted(cand, changed)


def _plain(value: Any) -> Any:
    """rclpy values (array.array, tuples) as plain Python lists."""
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    return list(value)
