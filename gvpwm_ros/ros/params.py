"""Node parameters: one table per node (name, default, description), used twice.

- The node declares every entry with a ``ParameterDescriptor`` (description, read-only) and its default, and
  refuses to start when a parameter file or ``-p`` names a parameter it does not have (rclpy alone would
  silently ignore it): ``declare(node, SPEC)``.
- The launcher checks a YAML configuration against the same table before it starts anything, so an unknown
  name or a wrong type is a clear error, not a node that dies later: ``validate(node_name, SPEC, values)``.

Only plain values (bool, int, float, str, and lists of them) are ROS parameters. A ``dict`` in a launch file
for a str parameter whose description says "JSON" (e.g. planner_node's ``planner_overrides``) is passed as JSON.
This module imports rclpy only inside ``declare``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from types import SimpleNamespace


@dataclass(frozen=True)
class Param:
    name: str
    default: bool | int | float | str
    description: str


RCLPY_OWN = (Param("use_sim_time", False, "rclpy's own: the node's time is /clock's (sim_node's simulated time)"),)
"""Parameters every rclpy node declares itself; a configuration may set them for any node."""


def spec_table(spec: tuple[Param, ...]) -> dict[str, Param]:
    return {p.name: p for p in spec}


def coerce(node_name: str, param: Param, value):
    """``value`` as the parameter's type (int -> float allowed, dict -> JSON for str), else ValueError."""
    kind = type(param.default)
    where = f"{node_name}.{param.name}"
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind is str:
        if isinstance(value, str):
            return value
        if isinstance(value, (dict, list)):
            return json.dumps(value)
        if value is None:
            return ""
    raise ValueError(f"{where} must be a {kind.__name__} ({param.description}), got {value!r}")


def validate(node_name: str, spec: tuple[Param, ...], values: dict | None) -> dict:
    """The parameters of ``values`` coerced to their types; unknown names are a ValueError listing the known."""
    table = spec_table(spec + RCLPY_OWN)
    values = dict(values or {})
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ValueError(f"{node_name}: unknown parameter(s) {', '.join(unknown)}; "
                         f"{node_name} has: {', '.join(sorted(table))}")
    return {name: coerce(node_name, table[name], value) for name, value in values.items()}


def declare(node, spec: tuple[Param, ...]) -> SimpleNamespace:
    """Declare every parameter of ``spec`` on ``node`` (read-only, with its description) and return their values.

    Raises ValueError when the node was given parameters it does not declare (a typo in a YAML file)."""
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for p in spec:
        descriptor = ParameterDescriptor(description=p.description, read_only=True)
        values[p.name] = node.declare_parameter(p.name, p.default, descriptor).value
    overrides = set(getattr(node, "_parameter_overrides", {}))  # what --params-file / -p gave this node
    unknown = sorted(overrides - set(node._parameters))  # declared: these and rclpy's own (use_sim_time)
    if unknown:
        raise ValueError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)}; "
                         f"known: {', '.join(p.name for p in spec)}")
    return SimpleNamespace(**values)


def describe(spec: tuple[Param, ...]) -> str:
    """A Markdown table of the parameters (for docs/interfaces.md)."""
    rows = ["| Parameter | Default | Description |", "|---|---|---|"]
    rows += [f"| `{p.name}` | `{json.dumps(p.default)}` | {p.description} |" for p in spec]
    return "\n".join(rows)


def doc_tables(text: str, nodes: dict[str, tuple[Param, ...]], section: str = "## Parameters") -> str:
    """``text`` (a Markdown document) with the table under each ``### <node>`` heading of its ``section`` replaced
    by ``describe`` of that node's table: the document's parameter tables generated from the one source.

    ValueError when the section, or a node's heading or table in it, is missing, or the section has a heading of a
    node that ``nodes`` does not name (a stale one)."""
    lines = text.split("\n")
    try:
        start = lines.index(section)
    except ValueError:
        raise ValueError(f"no {section!r} section") from None
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    headings = {lines[i][4:].strip(): i for i in range(start, end) if lines[i].startswith("### ")}
    stale = sorted(set(headings) - set(nodes))
    if stale:
        raise ValueError(f"{section} has sections of no node: {stale}")
    for name in sorted(nodes, key=lambda n: -headings.get(n, -1)):  # bottom up: earlier indices stay valid
        if name not in headings:
            raise ValueError(f"{section} has no '### {name}' section")
        first = next((i for i in range(headings[name] + 1, end) if lines[i].startswith("|")), None)
        if first is None or any(lines[i].startswith("### ") for i in range(headings[name] + 1, first)):
            raise ValueError(f"'### {name}' has no parameter table")
        last = first
        while last + 1 < end and lines[last + 1].startswith("|"):
            last += 1
        lines[first:last + 1] = describe(nodes[name]).split("\n")
    return "\n".join(lines)
