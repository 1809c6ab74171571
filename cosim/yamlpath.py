"""YAML with line numbers: every value is addressed by its key path.

`load_yaml(text, source)` returns a `Doc`: the plain data plus the line of every
key path, so a schema error can say `wind.speed_mps (line 12)`. Overrides from
the command line (`--set wind.speed_mps=8`) are applied to the same tree and are
reported as coming from the command line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import yaml

from cosim.errors import UserError

_MISSING = object()
# A scenario has a few hundred values. Aliases of aliases can make a small file expand to
# billions ("billion laughs"); past this many values it is not a scenario.
MAX_VALUES = 10_000


def _to_python(node, path: tuple, lines: dict, source: str, active: frozenset = frozenset()):
    line = lines[path] = node.start_mark.line + 1
    if len(lines) > MAX_VALUES:
        raise UserError(f"{source}, line {line}: more than {MAX_VALUES} values (aliases expanding without end?)")
    if id(node) in active:  # an alias of its own ancestor (`&a [*a]`): the tree would be infinite
        raise UserError(f"{source}, line {line}: {dotted(path) or 'the document'} refers to itself (a recursive alias)")
    active = active | {id(node)}
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise UserError(f"{source}, line {key_node.start_mark.line + 1}: keys must be plain names")
            key = key_node.value
            if key in out:
                raise UserError(f"{source}, line {key_node.start_mark.line + 1}: duplicate key {'.'.join(map(str, path + (key,)))}")
            out[key] = _to_python(value_node, path + (key,), lines, source, active)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(item, path + (i,), lines, source, active) for i, item in enumerate(node.value)]
    try:
        return yaml.safe_load(yaml.serialize(node))
    except yaml.YAMLError as exc:  # a scalar the safe loader will not build (`!!binary` garbage, a stray `...`)
        raise UserError(f"{source}, line {line}: {dotted(path) or 'the document'}: cannot read this value "
                        f"({getattr(exc, 'problem', None) or exc})") from None


def dotted(path: tuple) -> str:
    return ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in path).replace(".[", "[")


@dataclass
class Doc:
    """Parsed YAML data with the source line of each key path."""

    data: Any
    source: str
    lines: dict = field(default_factory=dict)

    def where(self, path: tuple) -> str:
        p = tuple(path)
        while p and p not in self.lines:
            p = p[:-1]
        line = self.lines.get(p)
        if line == 0:
            return f"{dotted(path)} (from --set)"
        return f"{dotted(path)} ({self.source}, line {line})" if line else f"{dotted(path)} ({self.source})"

    def error(self, path: tuple, message: str) -> UserError:
        return UserError(f"{self.where(path)}: {message}")

    def set(self, dotted_path: str, value_text: str) -> None:
        """Apply a `--set key.path=value` override; the value is parsed as YAML."""
        parts = dotted_path.split(".")
        keys = tuple(int(k) if k.isdigit() else k for k in parts)
        if not all(parts):
            raise UserError(f"--set {dotted_path}={value_text}: empty key in the path")
        try:
            value = yaml.safe_load(value_text)
        except yaml.YAMLError as exc:
            raise UserError(f"--set {dotted_path}: value {value_text!r} is not valid YAML ({exc.problem})") from None
        node = self.data
        for i, key in enumerate(keys[:-1]):
            try:
                node = node[key]
            except (KeyError, IndexError, TypeError):
                if isinstance(node, dict):
                    node[key] = {}
                    node = node[key]
                else:
                    raise UserError(f"--set {dotted_path}: {dotted(keys[: i + 1])} does not exist") from None
        try:
            node[keys[-1]] = value
        except (IndexError, TypeError):
            raise UserError(f"--set {dotted_path}: cannot set {dotted(keys)}") from None
        self.lines[keys] = 0


def load_yaml(text: str, source: str) -> Doc:
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}, line {mark.line + 1}" if mark else source
        raise UserError(f"{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    except RecursionError:  # PyYAML's composer recurses once per level: `[[[[...` a thousand deep
        raise UserError(f"{source}: nested too deeply to be a scenario") from None
    if root is None:
        raise UserError(f"{source}: the file is empty")
    lines: dict = {}
    try:
        data = _to_python(root, (), lines, source)
    except RecursionError:
        raise UserError(f"{source}: nested too deeply to be a scenario") from None
    if not isinstance(data, dict):
        raise UserError(f"{source}, line 1: a scenario is a mapping of sections (area, flight, devices, ...)")
    return Doc(data, source, lines)


class Section:
    """Typed, range-checked reads from one mapping of a Doc; unknown keys are errors."""

    def __init__(self, doc: Doc, path: tuple, required: bool = False):
        self.doc = doc
        self.path = tuple(path)
        node = doc.data
        for key in self.path:
            node = node.get(key, _MISSING) if isinstance(node, dict) else node[key]
            if node is _MISSING:
                if required:
                    raise doc.error(self.path, "missing section")
                node = {}
                break
        if node is None:
            node = {}
        if not isinstance(node, dict):
            raise doc.error(self.path, f"must be a mapping, got {type(node).__name__}")
        self.node = node
        self.used: set = set()

    def sub(self, key: str, required: bool = False) -> "Section":
        self.used.add(key)
        return Section(self.doc, self.path + (key,), required)

    def raw(self, key: str, default=_MISSING):
        self.used.add(key)
        if key not in self.node:
            if default is _MISSING:
                raise self.doc.error(self.path + (key,), "missing key")
            return default
        return self.node[key]

    def number(self, key: str, default=_MISSING, lo: float | None = None, hi: float | None = None,
               integer: bool = False, lo_open: bool = False) -> float:
        value = self.raw(key, default)
        path = self.path + (key,)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.doc.error(path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise self.doc.error(path, f"must be finite, got {value!r}")
        if integer and int(value) != value:
            raise self.doc.error(path, f"must be a whole number, got {value!r}")
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise self.doc.error(path, f"must be {'>' if lo_open else '>='} {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise self.doc.error(path, f"must be <= {hi}, got {value!r}")
        return int(value) if integer else float(value)

    def choice(self, key: str, options: tuple, default=_MISSING):
        value = self.raw(key, default)
        if value not in options:
            raise self.doc.error(self.path + (key,), f"must be one of {', '.join(map(str, options))}; got {value!r}")
        return value

    def text(self, key: str, default=_MISSING) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.doc.error(self.path + (key,), f"must be text, got {value!r}")
        return value

    def flag(self, key: str, default=_MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.doc.error(self.path + (key,), f"must be true or false, got {value!r}")
        return value

    def done(self) -> None:
        """Reject keys nobody read: a misspelt key must not be silently ignored."""
        unknown = [k for k in self.node if k not in self.used]
        if unknown:
            known = ", ".join(sorted(self.used)) or "none"
            raise self.doc.error(self.path + (unknown[0],), f"unknown key (known here: {known})")
