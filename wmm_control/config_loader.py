"""Params files, read one way by `wmm` and by every node (each node's pre-flight of its ``--params-file``).

A scenario is a ROS 2 params file: one section per node (``wmm_sim``, ``wmm_reference``, ``wmm_controller``;
``wmm_recorder`` in `wmm demo`'s), each holding exactly ``ros__parameters``. rcl parses the file for the
nodes; :func:`read_params_file` reads it first, bounded, and makes of it what rcl makes of it, so that `wmm run`
and the nodes run one experiment from one file or refuse it alike:

- a regular file (not a device, FIFO or directory) of at most :data:`MAX_BYTES`, in UTF-8, one YAML document
  (libyaml's syntax, as rcl's);
- no anchors, aliases or tags (rcl supports none of them; refusing them leaves no alias to expand);
- nesting at most :data:`MAX_DEPTH` mappings and lists deep; a list holds at most :data:`MAX_ITEMS` scalars,
  all of one type (rcl refuses ``[50, 50.0]`` and flattens ``[[1]]`` silently);
- no key twice in one mapping, no parameter twice once flattened (``gains: {kp: …}`` and ``gains.kp: …``), no
  node's section twice: ``wmm_sim``, ``/wmm_sim`` and ``/**/wmm_sim`` name one node (rcl merges them); other
  wildcards (``/**``) and namespaces are refused: a section names one node of this stack;
- plain scalars typed as rcl types them (:func:`ros_scalar`): ``50`` an integer, ``50.0`` and ``1e-3`` doubles,
  ``y``/``yes``/``on`` true, ``null`` the string 'null', an empty value refused; quoted scalars are strings.

Values are then checked against the schema by :func:`~wmm_control.params.coerce`, one rule for files and
``--set``: an integer where a double is declared is refused ("write 50.0"), as the nodes refuse it. Every
refusal is a :class:`~wmm_control.errors.ConfigError` of one line naming the file, the line, the section and
the parameter where there is one.

YAML other programs write (a bag's metadata.yaml and its ``custom_data`` entries) is read by the same bounds
(:func:`read_data_yaml`, :func:`parse_data_yaml`: size, UTF-8, one document, nesting and entries, no anchors,
aliases or tags) but typed as YAML types it, lists of mappings allowed.
"""

from __future__ import annotations

import json
import os
import re
import stat
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from wmm_control.errors import ConfigError
from wmm_control.params import SCHEMAS, ParamSpec, coerce

__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_ITEMS", "SECTIONS", "Param", "ParamsFile", "read_text", "read_yaml",
           "read_params_file", "read_data_yaml", "parse_data_yaml", "parse_value", "ros_scalar", "typed_section",
           "unknown_parameter", "params_files", "preflight"]

MAX_BYTES = 1_000_000  # a params file; the shipped ones are < 4 kB
MAX_DEPTH = 16  # mappings and lists inside each other; the schema needs 5 (file, section, ros__parameters, gains, kp)
MAX_ITEMS = 10_000  # entries of one list; the longest parameter of the schema has a few per joint or output
SECTIONS = (*SCHEMAS, "wmm_recorder")  # the nodes a params file of this stack may configure
ROS_OWN = ("use_sim_time", "start_type_description_service")  # rclpy's own (bool) parameters of every node

_PARSER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml, as rcl; the pure-Python parser otherwise
_SECTION = re.compile(r"(?:/\*\*/|/)?([A-Za-z_][A-Za-z0-9_]*)")
_NOT_REGULAR = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))
_ROS_OPTIONS_WITH_VALUE = {"-p", "--param", "-r", "--remap", "-e", "--enclave", "--params-file", "--log-level",
                           "--log-file-name", "--log-config-file"}


def _text(x: Any, limit: int = 60) -> str:
    """``x`` for a message: one line (non-printable characters escaped), at most ``limit`` characters."""
    s = x if isinstance(x, str) else os.fsdecode(x) if isinstance(x, (bytes, os.PathLike)) else repr(x)
    if not s.isprintable():
        s = repr(s)[1:-1]
    return s if len(s) <= limit else s[:limit] + "…"


def _reason(err: BaseException) -> str:
    return getattr(err, "strerror", None) or str(err)


# -- reading --------------------------------------------------------------------------------------------------
def _check_regular(name: str, st: os.stat_result, limit: int) -> None:
    for test, kind in _NOT_REGULAR:
        if test(st.st_mode):
            raise ConfigError(f"{name}: not a regular file ({kind})")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{name}: not a regular file")
    if st.st_size > limit:
        raise ConfigError(f"{name}: {st.st_size} bytes, more than the {limit} a params file may hold")


def read_text(path: str | Path, *, limit: int = MAX_BYTES) -> str:
    """The text of the regular file ``path``: at most ``limit`` bytes of UTF-8, or a ConfigError.

    Never opens a device, FIFO or directory (checked before opening, and again on the open file), never reads
    more than ``limit`` + 1 bytes, never blocks.
    """
    name = _text(path, 200)
    try:
        st = os.stat(path)
    except (OSError, ValueError) as err:  # ValueError: a NUL in the name
        raise ConfigError(f"{name}: cannot read ({_reason(err)})") from err
    _check_regular(name, st, limit)  # before opening: opening a device may do something
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except OSError as err:
        raise ConfigError(f"{name}: cannot read ({_reason(err)})") from err
    try:
        _check_regular(name, os.fstat(fd), limit)  # the file opened is the one checked
        chunks, left = [], limit + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as err:  # (a ConfigError of _check_regular passes as it is)
        raise ConfigError(f"{name}: cannot read ({_reason(err)})") from err
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > limit:
        raise ConfigError(f"{name}: more than the {limit} bytes a params file may hold")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise ConfigError(f"{name}:{line}: not UTF-8 (byte 0x{data[err.start]:02x} at offset {err.start})") from err


# -- scalars, typed as rcl types them (rcl_yaml_param_parser's get_value) -------------------------------------
_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_WS = r"[ \t\n\v\f\r]*"
_C_LONG = re.compile(_WS + r"([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))")  # strtol(s, &end, 0)
_C_DOUBLE = re.compile(_WS + r"[+-]?(?:(?P<dec>(?:[0-9]+\.?[0-9]*|\.[0-9]+))(?:[eE][+-]?[0-9]+)?|inf(?:inity)?"
                       r"|nan(?:\([0-9A-Za-z_]*\))?|0[xX](?P<hex>[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)"
                       r"(?:[pP][+-]?[0-9]+)?)", re.IGNORECASE)  # strtod
_DOT_SPECIAL = {f"{sign}.{word}": float(f"{sign or '+'}inf") for sign in ("", "+", "-")
                for word in ("inf", "Inf", "INF")} | {f".{word}": float("nan") for word in ("nan", "NaN", "NAN")}
_INT64 = (-(2 ** 63), 2 ** 63 - 1)


def _c_double(s: str) -> float | None:
    """strtod(s) when it reads all of ``s`` without ERANGE (overflow, underflow), else None."""
    m = _C_DOUBLE.fullmatch(s)
    if m is None:
        return None
    body = s.strip()
    if m.group("hex") is not None:
        try:
            x = float.fromhex(body)
        except OverflowError:
            return None
        mantissa = m.group("hex")
    elif "nan" in body.lower():
        return float("nan")
    else:
        x = float(body)
        mantissa = m.group("dec")
        if mantissa is None:  # inf / infinity
            return x
    if x in (float("inf"), float("-inf")):
        return None  # overflow
    if (x == 0.0 and any(c not in "0." for c in mantissa)) or 0.0 < abs(x) < sys.float_info.min:
        return None  # underflow
    return x


def ros_scalar(value: str, quoted: bool) -> bool | int | float | str:
    """A YAML scalar as rcl types it: quoted → str; else bool words, C integers (``010`` is 8, ``0x10`` 16),
    C doubles (``1e-3``, ``.inf``; out of range → str), else str."""
    if quoted:
        return value
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    m = _C_LONG.fullmatch(value)
    if m is not None:
        sign, hexa, octal, dec = m.groups()
        if dec is None or len(dec) <= 19:  # more decimal digits: out of range (and past int()'s digit limit)
            n = int(hexa, 16) if hexa is not None else int(octal, 8) if octal is not None else int(dec)
            n = -n if sign == "-" else n
            if _INT64[0] <= n <= _INT64[1]:
                return n
    if value in _DOT_SPECIAL:
        return _DOT_SPECIAL[value]
    x = _c_double(value)
    return value if x is None else x


# -- composing (iteratively: no recursion, whatever the nesting) -----------------------------------------------
class _Map(dict):
    """A YAML mapping: key (its text, as rcl takes it) → value, with the line of each key."""

    def __init__(self, line: int) -> None:
        super().__init__()
        self.line = line
        self.lines: dict[str, int] = {}


class _Seq(list):
    """A YAML list of scalars of one type."""

    def __init__(self, line: int) -> None:
        super().__init__()
        self.line = line


class _Frame:
    __slots__ = ("node", "key")

    def __init__(self, node: _Map | _Seq) -> None:
        self.node = node
        self.key: str | None = None  # mappings: the key whose value comes next


def _where(name: str, line: int | None, keys: Sequence[str]) -> str:
    """'FILE:LINE [section]: param' (as much of it as is known)."""
    out = name if line is None else f"{name}:{line}"
    keys = [_text(k) for k in keys]
    if len(keys) >= 2 and keys[1] == "ros__parameters":
        out += f" [{keys[0]}]"
        keys = keys[2:]
    return f"{out}: {'.'.join(keys)}" if keys else out


def _keys(stack: list[_Frame]) -> list[str]:
    return [f.key for f in stack if isinstance(f.node, _Map) and f.key is not None]


_NOTHING = object()
_KIND = {bool: "booleans", int: "integers", float: "doubles", str: "strings"}


def _unsupported(ev: yaml.Event) -> str:
    """Why a YAML event is refused: an alias, an anchor or a tag ('' when it is not)."""
    if isinstance(ev, yaml.AliasEvent):
        return f"alias *{_text(ev.anchor)}: anchors and aliases are not supported (nor by ROS 2)"
    if getattr(ev, "anchor", None) is not None:
        return f"anchor &{_text(ev.anchor)}: anchors and aliases are not supported (nor by ROS 2)"
    if getattr(ev, "tag", None) is not None:
        return f"tag {_text(ev.tag)}: tags are not supported (ROS 2 types a value by its text)"
    return ""


def _compose(text: str, name: str, *, numbered: bool = True) -> Any:
    """The one YAML document of ``text`` as _Map / _Seq / typed scalars (or _NOTHING), every rule above checked;
    messages start with ``name`` (and the line, when ``numbered``)."""
    stack: list[_Frame] = []
    root: Any = _NOTHING
    documents = 0

    def refuse(line: int | None, what: str) -> ConfigError:
        return ConfigError(f"{_where(name, line if numbered else None, _keys(stack))}: {what}")

    def attach(value: Any, line: int) -> None:
        nonlocal root
        if not stack:
            root = value
            return
        top = stack[-1]
        if isinstance(top.node, _Map):
            top.node[top.key] = value
            top.key = None
            return
        seq = top.node
        if len(seq) >= MAX_ITEMS:
            raise refuse(line, f"a list of more than {MAX_ITEMS} entries")
        if seq and type(value) is not type(seq[0]):
            whole = next((x for x in (seq[0], value) if type(x) is int), None)
            fix = f": write {whole}.0" if {type(seq[0]), type(value)} == {int, float} else ""
            raise refuse(line, f"a list mixes {_KIND[type(seq[0])]} and {_KIND[type(value)]} (ROS 2 refuses it){fix}")
        seq.append(value)

    try:
        for ev in yaml.parse(text, Loader=_PARSER):
            line = ev.start_mark.line + 1 if ev.start_mark is not None else None
            if isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise refuse(line, "a second YAML document (---): a params file holds one")
                continue
            if isinstance(ev, (yaml.StreamStartEvent, yaml.StreamEndEvent, yaml.DocumentEndEvent)):
                continue
            why = _unsupported(ev)
            if why:
                raise refuse(line, why)
            if isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                done = stack.pop()
                attach(done.node, done.node.line)
                continue
            top = stack[-1] if stack else None
            in_key = top is not None and isinstance(top.node, _Map) and top.key is None
            if isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                what = "mapping" if isinstance(ev, yaml.MappingStartEvent) else "list"
                if in_key:
                    raise refuse(line, f"a {what} as a key: keys are names")
                if top is not None and isinstance(top.node, _Seq):
                    raise refuse(line, f"a {what} inside a list: a list holds numbers, booleans or strings")
                if len(stack) >= MAX_DEPTH:
                    raise refuse(line, f"nested deeper than {MAX_DEPTH} levels")
                stack.append(_Frame(_Map(line) if what == "mapping" else _Seq(line)))
                continue
            quoted = ev.style in ("'", '"')
            if in_key:
                if ev.value == "" and not quoted:
                    raise refuse(line, "an empty key")
                if ev.value in top.node.lines:
                    first = top.node.lines[ev.value]
                    if len(stack) == 1:
                        raise refuse(line, f"section '{_text(ev.value)}' twice (lines {first} and {line}; ROS 2 "
                                           "would merge the two)")
                    raise refuse(line, f"'{_text(ev.value)}' twice in one mapping (lines {first} and {line}; "
                                       "ROS 2 would merge or overwrite silently)")
                top.key = ev.value
                top.node.lines[ev.value] = line
                continue
            if ev.value == "" and not quoted:
                raise refuse(line, "no value (write [] for an empty list, \"\" for an empty string)")
            attach(ros_scalar(ev.value, quoted), line)
    except yaml.YAMLError as err:  # where it stands: the parameter being read, if any
        raise refuse(*_malformed(err, text)) from err
    except UnicodeError as err:  # a command-line value that is not UTF-8 (surrogate escapes)
        raise ConfigError(f"{name}: not UTF-8") from err
    return root


def _malformed(err: yaml.YAMLError, text: str) -> tuple[int | None, str]:
    """(line, 'malformed YAML (…)') of a PyYAML error: its mark, or (ReaderError) the character's position."""
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        return (mark.line + 1 if mark is not None else None,
                f"malformed YAML ({_text(err.problem or err.context or 'syntax', 120)})")
    pos = getattr(err, "position", None)  # ReaderError: a character YAML does not allow
    return (text.count("\n", 0, pos) + 1 if isinstance(pos, int) else None,
            f"malformed YAML ({_text(getattr(err, 'reason', None) or err, 120)})")


# -- data files other programs write (a bag's metadata.yaml) --------------------------------------------------
def _check_data(text: str, name: str) -> None:
    """ConfigError unless ``text`` is one YAML document without anchors, aliases or tags, nested at most
    :data:`MAX_DEPTH` deep, with at most :data:`MAX_ITEMS` entries per mapping or list (a streaming check: the
    first alias of a "billion laughs" is refused before anything is built)."""
    open_: list[list[int]] = []  # per open collection: [nodes so far, nodes allowed]
    documents = 0
    try:
        for ev in yaml.parse(text, Loader=_PARSER):
            line = ev.start_mark.line + 1 if ev.start_mark is not None else None
            why = _unsupported(ev)
            if isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                why = why or ("a second YAML document (---)" if documents > 1 else "")
            elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                open_.pop()
            elif isinstance(ev, (yaml.ScalarEvent, yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                if open_:
                    open_[-1][0] += 1
                    if open_[-1][0] > open_[-1][1]:
                        why = why or f"more than {MAX_ITEMS} entries in one mapping or list"
                if not isinstance(ev, yaml.ScalarEvent):
                    open_.append([0, 2 * MAX_ITEMS if isinstance(ev, yaml.MappingStartEvent) else MAX_ITEMS])
                    if len(open_) > MAX_DEPTH:
                        why = why or f"nested deeper than {MAX_DEPTH} levels"
            if why:
                raise ConfigError(f"{name}:{line}: {why}" if line else f"{name}: {why}")
    except yaml.YAMLError as err:
        line, why = _malformed(err, text)
        raise ConfigError(f"{name}:{line}: {why}" if line else f"{name}: {why}") from err


def parse_data_yaml(text: str, name: str) -> Any:
    """YAML that another program wrote (a bag's ``custom_data`` entry), bounded as a params file is
    (:func:`_check_data`), then typed as YAML types it (``yaml.safe_load``; lists of mappings allowed); None when
    empty. A refusal is a one-line ConfigError starting with ``name``."""
    _check_data(text, name)
    return yaml.load(text, Loader=_PARSER)  # (nothing left to expand: no alias, no tag)


def read_data_yaml(path: str | Path, *, limit: int = MAX_BYTES) -> Any:
    """A YAML data file (a bag's metadata.yaml): :func:`read_text`'s checks (regular file, ``limit`` bytes,
    UTF-8), then :func:`parse_data_yaml`'s."""
    return parse_data_yaml(read_text(path, limit=limit), _text(path, 200))


# -- params files ---------------------------------------------------------------------------------------------
def read_yaml(path: str | Path) -> Any:
    """Another YAML file of this project (e.g. `wmm tune`'s scenario sets) read by the rules above: dicts, lists
    and ROS-typed scalars, or a one-line ConfigError (None for an empty file)."""
    doc = _compose(read_text(path), _text(path, 200))
    return None if doc is _NOTHING else doc


@dataclass(frozen=True)
class Param:
    """One parameter of a section: its value (bool, int, float, str or a list of one of them) and line."""

    value: Any
    line: int


@dataclass(frozen=True)
class ParamsFile:
    """A params file read and checked: per node section, its flattened parameters (``gains.kp``)."""

    name: str  # the path, as shown in messages
    sections: dict[str, dict[str, Param]]
    lines: dict[str, int]  # line of each section


def _section(name: str, key: str, line: int, known: Sequence[str]) -> str:
    """The node a section key names: 'wmm_sim', '/wmm_sim' and '/**/wmm_sim' all name wmm_sim."""
    m = _SECTION.fullmatch(key)
    if m is None:
        raise ConfigError(f"{name}:{line}: section '{_text(key)}': name one node ({', '.join(known)}); "
                          "wildcards other than /**/NODE and namespaces are not supported")
    if m.group(1) not in known:
        raise ConfigError(f"{name}:{line}: unknown node '{_text(key)}': expected one of {', '.join(known)} "
                          "(a section is named after its node)")
    return m.group(1)


def _flatten(tree: _Map, prefix: str, out: dict[str, Param], name: str, node: str) -> None:
    for key, val in tree.items():
        full = prefix + key
        line = tree.lines[key]
        if isinstance(val, _Map):
            _flatten(val, full + ".", out, name, node)  # at most MAX_DEPTH deep
            continue
        if full in out:
            raise ConfigError(f"{name}:{line} [{node}]: {_text(full)}: given twice (lines {out[full].line} and "
                              f"{line}; ROS 2 would keep the last silently)")
        out[full] = Param(list(val) if isinstance(val, _Seq) else val, line)


def read_params_file(path: str | Path, *, known: Sequence[str] = SECTIONS) -> ParamsFile:
    """Read and check a params file (every rule of this module but the schema); ConfigError of one line."""
    name = _text(path, 200)
    doc = _compose(read_text(path), name)
    if not isinstance(doc, _Map) or not doc:
        line = getattr(doc, "line", None)
        raise ConfigError(f"{_where(name, line, ())}: expected a mapping of node sections ({', '.join(known)})")
    sections: dict[str, dict[str, Param]] = {}
    lines: dict[str, int] = {}
    for key, body in doc.items():
        line = doc.lines[key]
        node = _section(name, key, line, known)
        if node in sections:
            raise ConfigError(f"{name}:{line}: section '{_text(key)}' configures {node} again (line {lines[node]}: "
                              f"{node}, /{node} and /**/{node} name one node; ROS 2 would merge the two)")
        if not isinstance(body, _Map) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], _Map):
            raise ConfigError(f"{name}:{line}: section '{_text(key)}' must hold exactly one mapping 'ros__parameters'")
        flat: dict[str, Param] = {}
        _flatten(body["ros__parameters"], "", flat, name, node)
        sections[node], lines[node] = flat, line
    return ParamsFile(name=name, sections=sections, lines=lines)


def parse_value(text: str, where: str, key: str) -> Any:
    """The value of ``--set node.KEY=TEXT``: what the line ``KEY: TEXT`` of a params file holds, by the same
    rules (so that a command line and a file never disagree)."""
    doc = _compose(f"{json.dumps(key)}: {text}", where, numbered=False)
    if not isinstance(doc, _Map) or list(doc) != [key]:
        raise ConfigError(f"{where}: {_text(key)}: expected one value, got {_text(text)}")
    val = doc[key]
    if isinstance(val, _Map):
        return dict(val)
    return list(val) if isinstance(val, _Seq) else val


def unknown_parameter(node: str, key: str, specs: Mapping[str, ParamSpec], where: str) -> ConfigError:
    """The error for a name ``node`` does not have, with the names it might have meant."""
    leaf = key.split(".")[-1]
    close = [k for k in specs if k.split(".")[-1] == leaf or k.startswith(key)]
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return ConfigError(f"{where}: unknown parameter '{_text(key)}' for {node}{hint}")


def typed_section(pf: ParamsFile, node: str, specs: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """The parameters of ``node``'s section checked against its schema (types, ranges, choices), by name."""
    out = {}
    for key, p in pf.sections.get(node, {}).items():
        where = f"{pf.name}:{p.line} [{node}]"
        spec = specs.get(key)
        if spec is not None:
            out[key] = coerce(spec, p.value, where)
        elif key in ROS_OWN:
            if not isinstance(p.value, bool):
                raise ConfigError(f"{where}: {key}: expected true or false, got {_text(p.value)}")
        elif not key.startswith("qos_overrides."):
            raise unknown_parameter(node, key, specs, where)
    return out


# -- the nodes' pre-flight ------------------------------------------------------------------------------------
def params_files(argv: Sequence[str]) -> list[str]:
    """The FILE of every ``--params-file FILE`` among the ROS arguments (``--ros-args … [--]``) of ``argv``."""
    files, ros, i = [], False, 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--ros-args":
            ros = True
        elif tok == "--":
            ros = False
        elif ros and tok in _ROS_OPTIONS_WITH_VALUE:
            if i + 1 == len(argv):
                if tok == "--params-file":
                    raise ConfigError("--params-file: expected a file after it")
                break
            if tok == "--params-file":
                files.append(argv[i + 1])
            i += 1
        i += 1
    return files


def preflight(argv: Sequence[str], schemas: Mapping[str, Mapping[str, ParamSpec]] | None = None) -> None:
    """Check every ``--params-file`` of a node's command line as `wmm run` checks a scenario, before rclpy
    parses it: ConfigError (one line) for the first refusal. ``schemas``: sections this node knows beyond the
    stack's three (the recorder's own); sections of another known node are checked but for its schema."""
    known = {**SCHEMAS, **(schemas or {})}
    for path in params_files(argv):
        pf = read_params_file(path, known=tuple(dict.fromkeys((*SECTIONS, *known))))
        for node, specs in known.items():
            typed_section(pf, node, specs)
