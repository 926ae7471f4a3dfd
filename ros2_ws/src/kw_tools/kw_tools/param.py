"""kw_param: node parameters through the standard rcl_interfaces services, as ``ros2 param``.

    kw_param list [NODE] [--param-type] [--param-prefixes P ...]
    kw_param get NODE NAME [--hide-type]          e.g. "Double value is: 0.5"
    kw_param set NODE NAME VALUE [NAME VALUE ...] the value read as YAML (1 integer, 1.0 double)
    kw_param describe NODE NAME ...               type, description, constraints
    kw_param dump NODE [--output-dir DIR | --print]
    kw_param load NODE FILE [--use-wildcard]

dump and load use ros2's parameter file format (``/node: {ros__parameters: {...}}``, nested
mappings for dotted names), the one ``--ros-args --params-file`` reads. A refused set or load
prints the node's reason and exits with code 1, as does a node, parameter or file not found.
Unlike ros2cli, load leaves out a read-only parameter whose value the file does not change
(saying so), so that loading what dump wrote succeeds.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import PARAMETER_SEPARATOR_STRING, get_parameter_value, parameter_dict_from_yaml_file
from rclpy.parameter import parameter_value_to_python

from kw_tools.graph import GraphError, add_verb, call_service, node_names, run_tool, settled, wait_for_node
from kw_tools.interfaces import InterfaceError

# ros2param's words for each parameter type (get's label; describe's and list's type names).
VALUE_LABELS = {
    ParameterType.PARAMETER_BOOL: "Boolean value is:",
    ParameterType.PARAMETER_INTEGER: "Integer value is:",
    ParameterType.PARAMETER_DOUBLE: "Double value is:",
    ParameterType.PARAMETER_STRING: "String value is:",
    ParameterType.PARAMETER_BYTE_ARRAY: "Byte values are:",
    ParameterType.PARAMETER_BOOL_ARRAY: "Boolean values are:",
    ParameterType.PARAMETER_INTEGER_ARRAY: "Integer values are:",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "Double values are:",
    ParameterType.PARAMETER_STRING_ARRAY: "String values are:",
    ParameterType.PARAMETER_NOT_SET: "Parameter not set.",
}
TYPE_NAMES = {
    ParameterType.PARAMETER_BOOL: "boolean", ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte array", ParameterType.PARAMETER_BOOL_ARRAY: "boolean array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array", ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array", ParameterType.PARAMETER_NOT_SET: "not set",
}
_VALUE_FIELDS = {
    ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_INTEGER: "integer_value",
    ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_STRING: "string_value",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value", ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}


def format_get(value: ParameterValue, hide_type: bool = False) -> str:
    """What ``ros2 param get`` prints for a value: its label and the value as the message holds it."""
    if value.type not in VALUE_LABELS:
        raise InterfaceError(f"unknown parameter type {value.type}")
    label = VALUE_LABELS[value.type]
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return "None" if hide_type else label
    held = getattr(value, _VALUE_FIELDS[value.type])
    return str(held) if hide_type else f"{label} {held}"


def format_descriptor(descriptor: ParameterDescriptor) -> list[str]:
    """What ``ros2 param describe`` prints for one parameter."""
    lines = [f"Parameter name: {descriptor.name}", f"  Type: {TYPE_NAMES[descriptor.type]}"]
    if descriptor.description:
        lines.append(f"  Description: {descriptor.description}")
    lines.append("  Constraints:")
    if descriptor.read_only:
        lines.append("    Read only: true")
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if ranges:
        lines += [f"    Min value: {ranges[0].from_value}", f"    Max value: {ranges[0].to_value}"]
        if ranges[0].step:
            lines.append(f"    Step: {ranges[0].step}")
    if descriptor.additional_constraints:
        lines.append(f"    Additional constraints: {descriptor.additional_constraints}")
    return lines


def parameter_file(node_name: str, values: dict[str, Any]) -> dict[str, Any]:
    """A node's parameters in ros2's parameter file layout: ``{node: {ros__parameters: tree}}``,
    a dotted name nested (``a.b: 1`` as ``a: {b: 1}``), names sorted."""
    tree: dict[str, Any] = {}
    for name in sorted(values):
        *parents, leaf = name.split(PARAMETER_SEPARATOR_STRING)
        branch = tree
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = values[name]
    return {node_name: {"ros__parameters": tree}}



def _names(node: Node, target: str, timeout: float, prefixes: Sequence[str] = ()) -> list[str]:
    response = call_service(node, ListParameters, f"{target}/list_parameters",
                            ListParameters.Request(prefixes=list(prefixes)), timeout)
    return sorted(response.result.names)


def _get(node: Node, target: str, names: list[str], timeout: float) -> list[ParameterValue]:
    return list(call_service(node, GetParameters, f"{target}/get_parameters",
                             GetParameters.Request(names=names), timeout).values)


def _describe(node: Node, target: str, names: list[str], timeout: float) -> list[ParameterDescriptor]:
    return list(call_service(node, DescribeParameters, f"{target}/describe_parameters",
                             DescribeParameters.Request(names=names), timeout).descriptors)


def _set(node: Node, target: str, parameters: list[ParameterMsg], timeout: float) -> list:
    return list(call_service(node, SetParameters, f"{target}/set_parameters",
                             SetParameters.Request(parameters=parameters), timeout).results)


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print the parameter names of a node (or of every node that serves them)."""
    if args.node_name:
        targets = [wait_for_node(node, args.node_name, args.timeout)]
    else:
        services = dict(settled(node, node.get_service_names_and_types, args.spin_time))
        targets = [n for n in node_names(node) if f"{n}/list_parameters" in services]
    for target in targets:
        names = _names(node, target, args.timeout, args.param_prefixes)
        if not args.node_name:
            print(f"{target}:")
        types = ({d.name: TYPE_NAMES[d.type] for d in _describe(node, target, names, args.timeout)}
                 if args.param_type else {})
        for name in names:
            print(f"  {name} (type: {types[name]})" if args.param_type else f"  {name}")
    return 0


def cmd_get(node: Node, args: argparse.Namespace) -> int:
    """Print one parameter's value with its type label."""
    target = wait_for_node(node, args.node_name, args.timeout)
    values = _get(node, target, [args.parameter_name], args.timeout)
    if not values:
        raise GraphError(f"parameter {args.parameter_name} is not set on {target}")
    print(format_get(values[0], args.hide_type))
    return 1 if values[0].type == ParameterType.PARAMETER_NOT_SET else 0


def cmd_set(node: Node, args: argparse.Namespace) -> int:
    """Set parameters (name value pairs), each value read as YAML; print the node's answer."""
    pairs = args.params_and_values
    if len(pairs) % 2:
        raise InterfaceError(f"parameters must come as name value pairs: got {len(pairs)} argument(s)")
    target = wait_for_node(node, args.node_name, args.timeout)
    named = list(zip(pairs[::2], pairs[1::2]))
    parameters = [ParameterMsg(name=name, value=get_parameter_value(text)) for name, text in named]
    failed = False
    for (name, _), result in zip(named, _set(node, target, parameters, args.timeout)):
        prefix = f"{name}: " if len(named) > 1 else ""
        word = "Set parameter successful" if result.successful else "Setting parameter failed"
        text = prefix + word + (f": {result.reason}" if result.reason else "")
        print(text, file=sys.stdout if result.successful else sys.stderr)
        failed = failed or not result.successful
    return 1 if failed else 0


def cmd_describe(node: Node, args: argparse.Namespace) -> int:
    """Print the descriptors of parameters."""
    target = wait_for_node(node, args.node_name, args.timeout)
    for descriptor in _describe(node, target, args.parameter_names, args.timeout):
        print("\n".join(format_descriptor(descriptor)))
    return 0


def cmd_dump(node: Node, args: argparse.Namespace) -> int:
    """Write (or print) every parameter of a node as a parameter file."""
    target = wait_for_node(node, args.node_name, args.timeout)
    names = _names(node, target, args.timeout)
    values = {name: parameter_value_to_python(v) for name, v in zip(names, _get(node, target, names, args.timeout))}
    text = yaml.dump(parameter_file(target, values), default_flow_style=False)
    if args.print:
        print(text)
        return 0
    directory = Path(args.output_dir)
    if not directory.is_dir():
        raise InterfaceError(f"--output-dir {directory}: not a directory")
    path = directory / (target.lstrip("/").replace("/", "__") + ".yaml")
    print("Saving to: ", path)
    path.write_text(text)
    return 0


def cmd_load(node: Node, args: argparse.Namespace) -> int:
    """Set a node's parameters from a parameter file; print each result."""
    target = wait_for_node(node, args.node_name, args.timeout)
    path = Path(args.parameter_file)
    if not path.is_file():
        raise InterfaceError(f"parameter file {path}: no such file")
    try:
        parameters = list(parameter_dict_from_yaml_file(str(path), args.use_wildcard, target_nodes=[target]).values())
    except (RuntimeError, ValueError, yaml.YAMLError) as error:  # what rclpy's reader raises
        raise InterfaceError(f"parameter file {path}: {error}".replace("\n", " ")) from None
    # A read-only parameter that the file gives its present value (every one, in a file that
    # dump wrote) is left alone: setting it would fail, and nothing is to change.
    names = [p.name for p in parameters]
    current = dict(zip(names, _get(node, target, names, args.timeout)))
    read_only = {d.name for d in _describe(node, target, names, args.timeout) if d.read_only}
    unchanged = [p for p in parameters if p.name in read_only and _same(current.get(p.name), p.value)]
    for parameter in unchanged:
        print(f"Parameter {parameter.name} unchanged (read-only)")
    parameters = [p for p in parameters if p not in unchanged]
    failed = False
    for parameter, result in zip(parameters, _set(node, target, parameters, args.timeout) if parameters else []):
        word = "successful" if result.successful else "failed"
        text = f"Set parameter {parameter.name} {word}" + (f": {result.reason}" if result.reason else "")
        print(text, file=sys.stdout if result.successful else sys.stderr)
        failed = failed or not result.successful
    return 1 if failed else 0


def _same(a: ParameterValue | None, b: ParameterValue) -> bool:
    return a is not None and a.type == b.type and parameter_value_to_python(a) == parameter_value_to_python(b)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_param."""
    parser = argparse.ArgumentParser(prog="kw_param", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler, help_text: str, node_optional: bool = False) -> argparse.ArgumentParser:
        p = add_verb(sub, name, handler, help_text)
        p.add_argument("--timeout", type=float, default=5.0,
                       help="s to wait for the node and for each of its answers (default 5)")
        p.add_argument("node_name", nargs="?" if node_optional else None, help="the node's full name, e.g. /kw_sim_node")
        return p

    p = add("list", cmd_list, "list the parameters of a node (or of every node)", node_optional=True)
    p.add_argument("--param-type", action="store_true", help="print each parameter's type too")
    p.add_argument("--param-prefixes", nargs="+", default=[], metavar="P", help="only parameters with these prefixes")
    p = add("get", cmd_get, "print a parameter's value")
    p.add_argument("parameter_name")
    p.add_argument("--hide-type", action="store_true", help="print the value alone")
    p = add("set", cmd_set, "set parameters")
    p.add_argument("params_and_values", nargs="+", metavar="NAME VALUE", help="name value [name value ...]")
    p = add("describe", cmd_describe, "print parameters' descriptors")
    p.add_argument("parameter_names", nargs="+")
    p = add("dump", cmd_dump, "write a node's parameters to a parameter file")
    p.add_argument("--output-dir", default=".", help="folder of the file (default .)")
    p.add_argument("--print", action="store_true", help="print the file instead of writing it")
    p = add("load", cmd_load, "set a node's parameters from a parameter file")
    p.add_argument("parameter_file")
    p.add_argument("--use-wildcard", action="store_true", help="also the parameters under '/**'")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_param; 1 when a node, parameter, value or file is wrong or refused."""
    return run_tool("kw_param", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
