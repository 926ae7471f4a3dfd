"""Message types by name: import, convert to plain data and back (YAML to message), the
``ros2msg`` definition text, and the interfaces an ament prefix holds.

rosidl_runtime_py is not available from PyPI, so this module does the little of it the tools
need (``message_to_yaml``'s options, ``set_message_fields``, ``get_interface_path``,
``get_*_interfaces``), for any interface package installed in an ament prefix (the standard
ones and kw_msgs).
The prefixes searched are those of AMENT_PREFIX_PATH, then the running Python's own prefix
(``sys.prefix``: the venv the ROS packages are installed into), so that a plain venv activation,
without the project's environment script, finds the definitions too.
"""
from __future__ import annotations

import array
import importlib
import os
import re
import sys
from pathlib import Path
from typing import Any, Iterator

import numpy
import yaml

PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)
# A constant's declaration after its type: NAME=value (a field's default has no '=').
CONSTANT = re.compile(r"^[A-Za-z]\w*\s*=")
# One separator line between the definitions of a message and its dependencies, as rosbag2 writes it.
DEFINITION_SEPARATOR = "=" * 80


class InterfaceError(ValueError):
    """A type name that is malformed, or whose package or definition cannot be found."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``) into (package, kind, name)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] not in ("msg", "srv", "action"):
        raise InterfaceError(f"malformed interface type {type_name!r}: expected 'package/msg/Type'")
    return parts[0], parts[1], parts[2]


def import_type(type_name: str) -> type:
    """Import the Python class of an interface named like ``sensor_msgs/msg/JointState``."""
    package, kind, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError) as error:
        raise InterfaceError(f"cannot import interface type {type_name!r}: {error}") from error


def ament_prefixes() -> list[Path]:
    """The ament prefixes to search: AMENT_PREFIX_PATH's, then ``sys.prefix`` if it is not one of them."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if Path(sys.prefix) not in prefixes:
        prefixes.append(Path(sys.prefix))
    return prefixes


def package_share(package: str) -> Path:
    """The share folder of an installed package: the first prefix whose ament index lists it."""
    for prefix in ament_prefixes():
        if (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).is_file():
            return prefix / "share" / package
    searched = os.pathsep.join(str(p) for p in ament_prefixes())
    raise InterfaceError(f"package {package!r} is in no ament prefix (searched {searched})")


def _definition_file(package: str, name: str) -> Path:
    path = package_share(package) / "msg" / f"{name}.msg"
    if not path.is_file():
        raise InterfaceError(f"no definition {path} for {package}/msg/{name}")
    return path


def _field_base_type(type_token: str) -> str:
    """The element type of a field's type token: strip array and string bounds."""
    return re.sub(r"(\[[^\]]*\]|<=\d+)", "", type_token)


def _dependencies(package: str, text: str) -> Iterator[tuple[str, str]]:
    """The (package, name) of every non-primitive field type of a definition, in order."""
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        type_token, rest = (line.split(None, 1) + [""])[:2]
        if CONSTANT.match(rest):
            continue
        base = _field_base_type(type_token)
        if base in PRIMITIVE_TYPES:
            continue
        if base == "Header":
            yield "std_msgs", "Header"
        elif "/" in base:
            dep_package, dep_name = base.split("/")[0], base.split("/")[-1]
            yield dep_package, dep_name
        else:
            yield package, base


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of a message: its own text, then each dependency's.

    This is the schema text rosbag2 stores in an MCAP file (encoding ``ros2msg``): dependencies
    follow the main definition, each after a line of '=' and a ``MSG: pkg/Name`` line.
    """
    package, kind, name = split_type_name(type_name)
    if kind != "msg":
        raise InterfaceError(f"{type_name}: only message types have a ros2msg definition")
    main_text = _definition_file(package, name).read_text()
    sections = [main_text.rstrip("\n")]
    seen = {(package, name)}
    pending = list(_dependencies(package, main_text))
    while pending:
        dep = pending.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dep_text = _definition_file(*dep).read_text()
        sections.append(f"{DEFINITION_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text.rstrip(chr(10))}")
        pending.extend(_dependencies(dep[0], dep_text))
    return "\n".join(sections) + "\n"


def to_plain(value: Any, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False) -> Any:
    """A message (or field value) as plain dicts, lists and scalars, in field order.

    The options are ``ros2 topic echo``'s: strings and sequences longer than ``truncate_length``
    are cut there and end with ``'...'``; ``no_arr`` and ``no_str`` print a field of an array or
    string type as a placeholder (``'<array type: double[3]>'``, ``'<sequence type: double,
    length: 2>'``, ``'<string length: 5>'``)."""
    if hasattr(value, "get_fields_and_field_types"):
        plain = {}
        for field, field_type in value.get_fields_and_field_types().items():
            item = getattr(value, field)
            if no_arr and _is_array_type(field_type):
                plain[field] = _array_placeholder(field_type, len(item))
            elif no_str and _base_type(field_type) in ("string", "wstring") and not _is_array_type(field_type):
                plain[field] = f"<string length: {len(item)}>"
            else:
                plain[field] = to_plain(item, truncate_length, no_arr, no_str)
        return plain
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        items = [to_plain(item, truncate_length, no_arr, no_str) for item in value[:truncate_length]]
        return items + ["..."] if truncate_length is not None and len(value) > truncate_length else items
    if isinstance(value, numpy.generic):
        return value.item()
    if isinstance(value, str) and truncate_length is not None and len(value) > truncate_length:
        return value[:truncate_length] + "..."
    return value


# Field types as rosidl's Python classes name them: "double[3]", "sequence<double>",
# "sequence<double, 5>", "string<=10", "kw_msgs/GaitEvent".
_SEQUENCE = re.compile(r"^sequence<([^,>]+)(?:,\s*(\d+))?>$")


def _is_array_type(field_type: str) -> bool:
    return field_type.endswith("]") or field_type.startswith("sequence<")


def _base_type(field_type: str) -> str:
    match = _SEQUENCE.match(field_type)
    return re.sub(r"(\[\d*\]|<=\d+)$", "", match.group(1) if match else field_type)


def _array_placeholder(field_type: str, length: int) -> str:
    """What ``--no-arr`` prints for a field: fixed arrays by type, sequences with their length."""
    match = _SEQUENCE.match(field_type)
    if not match:
        return f"<array type: {field_type}>"
    element = match.group(1) if match.group(2) is None else f"{match.group(1)}[{match.group(2)}]"
    return f"<sequence type: {element}, length: {length}>"


def select_field(msg: Any, path: str) -> Any:
    """The value at a dotted field path (``echo --field pose.position``); InterfaceError naming the
    path and the fields there when a part is not a field."""
    parts = [p for p in path.split(".") if p]
    if not parts:
        raise InterfaceError(f"invalid field {path!r}: expected names separated by '.'")
    value = msg
    for depth, part in enumerate(parts):
        fields = list(value.get_fields_and_field_types()) if hasattr(value, "get_fields_and_field_types") else []
        if part not in fields:
            where = ".".join(parts[:depth]) or type(msg).__name__
            known = ", ".join(fields) if fields else "none: it is not a message"
            raise InterfaceError(f"invalid field {path!r}: {where} has no field {part!r} (fields: {known})")
        value = getattr(value, part)
    return value


# --- YAML to message (rosidl_runtime_py's set_message_fields) ------------------------------------

_INT_RANGES = {f"{sign}int{bits}": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
               for sign in ("", "u") for bits in (8, 16, 32, 64)}
_INT_RANGES.update(byte=(0, 255), octet=(0, 255), char=(0, 255))
_FLOAT_TYPES = ("float", "double", "float32", "float64", "long double")
_STRING_TYPES = ("string", "wstring")


def message_from_yaml(msg_class: type, text: str, what: str = "values",
                      now_fields: list[list[str]] | None = None) -> Any:
    """A message of ``msg_class`` with the fields that the YAML mapping ``text`` gives (``pub`` and
    ``service call``'s VALUES); InterfaceError naming the field for an unknown field or a value of
    the wrong type, or the line and column of bad YAML. With ``now_fields`` a list, a
    builtin_interfaces/Time field given as ``now`` is left for the caller to stamp
    (:func:`stamp_now`) and its path appended."""
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise InterfaceError(f"{what} are not valid YAML: {' '.join(str(error).split())}") from None
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise InterfaceError(f"{what} must be a YAML mapping of field names to values (e.g. '{{a: 1}}'), "
                             f"not {type(values).__name__} {values!r}")
    msg = msg_class()
    set_message_fields(msg, values, now_fields=now_fields)
    return msg


def stamp_now(msg: Any, now_fields: list[list[str]], now: Any) -> None:
    """Set each builtin_interfaces/Time field that :func:`message_from_yaml` found as ``now``."""
    for path in now_fields:
        target = msg
        for part in path[:-1]:
            target = getattr(target, part)
        setattr(target, path[-1], now)


def set_message_fields(msg: Any, values: dict, prefix: str = "", now_fields: list[list[str]] | None = None) -> None:
    """Set the fields of ``msg`` from plain ``values`` (nested dicts and lists), checking each
    value against its field's type; InterfaceError names the field (``header.stamp.sec``)."""
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        path = f"{prefix}{name}"
        if name not in fields:
            raise InterfaceError(f"unknown field {path!r} of {_type_name(msg)} (fields: {', '.join(fields) or 'none'})")
        if value == "now" and fields[name] == "builtin_interfaces/Time" and now_fields is not None:
            now_fields.append(path.split("."))
            continue
        if isinstance(value, dict) and hasattr(getattr(msg, name), "get_fields_and_field_types"):
            set_message_fields(getattr(msg, name), value, f"{path}.", now_fields)
            continue
        try:
            setattr(msg, name, _field_value(getattr(msg, name), fields[name], value, path))
        except InterfaceError:
            raise
        except (AssertionError, TypeError, ValueError) as error:  # what rosidl's setters raise
            raise InterfaceError(f"field {path!r}: {error}") from None


def _type_name(msg: Any) -> str:
    module = type(msg).__module__.split(".")
    return f"{module[0]}/{module[1]}/{type(msg).__name__}" if len(module) >= 2 else type(msg).__name__


def _field_value(current: Any, field_type: str, value: Any, path: str) -> Any:
    if _is_array_type(field_type):
        if not isinstance(value, list):
            raise InterfaceError(f"field {path!r} is {field_type}: expected a list, got {value!r}")
        element_type = _base_type(field_type)
        fixed = re.search(r"\[(\d+)\]$", field_type)
        if fixed and len(value) != int(fixed.group(1)):
            raise InterfaceError(f"field {path!r} is {field_type}: expected {fixed.group(1)} items, got {len(value)}")
        if "/" in element_type:
            element_class = type(current[0]) if len(current) else _import_field_class(element_type)
            items = []
            for k, item in enumerate(value):
                element = element_class()
                items.append(_field_value(element, element_type, item, f"{path}[{k}]"))
            return items
        return [_scalar(element_type, item, f"{path}[{k}]") for k, item in enumerate(value)]
    if hasattr(current, "get_fields_and_field_types"):
        if not isinstance(value, dict):
            raise InterfaceError(f"field {path!r} is a {field_type}: expected a mapping of its fields, got {value!r}")
        set_message_fields(current, value, f"{path}.")
        return current
    return _scalar(_base_type(field_type), value, path)


def _import_field_class(element_type: str) -> type:
    package, name = element_type.split("/")[0], element_type.split("/")[-1]
    return import_type(f"{package}/msg/{name}")


def _scalar(field_type: str, value: Any, path: str) -> Any:
    """A primitive value checked against its type (no silent conversion of a wrong one)."""
    def wrong(expected: str) -> InterfaceError:
        return InterfaceError(f"field {path!r} is {field_type}: expected {expected}, got {value!r}")

    if field_type == "boolean" or field_type == "bool":
        if not isinstance(value, bool):
            raise wrong("true or false")
        return value
    if field_type in _INT_RANGES:
        if field_type in ("byte", "octet") and isinstance(value, bytes) and len(value) == 1:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer")
        low, high = _INT_RANGES[field_type]
        if not low <= value <= high:
            raise wrong(f"an integer in [{low}, {high}]")
        return bytes([value]) if field_type in ("byte", "octet") else value
    if field_type in _FLOAT_TYPES:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise wrong("a number")
        return float(value)
    if field_type in _STRING_TYPES:
        if not isinstance(value, str):
            # YAML reads 1, true or a date unquoted; a string field asks for the text quoted.
            raise wrong("a string (quote it: '...')")
        return value
    raise InterfaceError(f"field {path!r}: type {field_type} is not supported")


# --- the interfaces of the ament prefixes (ros2 interface list / show) ---------------------------

def list_interfaces() -> dict[str, list[str]]:
    """Every interface of the ament prefixes by kind ("msg", "srv", "action"): sorted
    ``pkg/kind/Name`` names, from the ament index's ``rosidl_interfaces`` resources."""
    found: dict[str, set[str]] = {"msg": set(), "srv": set(), "action": set()}
    for prefix in ament_prefixes():
        index = prefix / "share" / "ament_index" / "resource_index" / "rosidl_interfaces"
        if not index.is_dir():
            continue
        for resource in index.iterdir():
            for line in resource.read_text().splitlines():
                kind, _, file_name = line.strip().partition("/")
                stem, _, extension = file_name.rpartition(".")
                if kind in found and extension in ("msg", "srv", "action"):
                    found[kind].add(f"{resource.name}/{kind}/{stem}")
    return {kind: sorted(names) for kind, names in found.items()}


def interface_path(type_name: str) -> Path:
    """The definition file (.msg, .srv, .action) of ``pkg/kind/Name``."""
    package, kind, name = split_type_name(type_name)
    path = package_share(package) / kind / f"{name}.{kind}"
    if not path.is_file():
        raise InterfaceError(f"no definition {path} for {type_name}")
    return path


def show_interface(type_name: str, comments: bool = True, nested_comments: bool = False) -> str:
    """A definition as ``ros2 interface show`` prints it: its text, each field of a message type
    followed by that type's definition indented one tab more (without its comments unless
    ``nested_comments``); ``comments`` False drops comments and blank lines at the top level."""
    lines: list[str] = []
    _show(interface_path(type_name), split_type_name(type_name)[0], comments, nested_comments, 0, lines)
    return "\n".join(lines) + "\n"


def _show(path: Path, package: str, comments: bool, nested_comments: bool, level: int, out: list[str]) -> None:
    for raw in path.read_text().splitlines():
        text = raw.rstrip()
        code = text.split("#", 1)[0].strip()
        if not comments:
            if not code:
                continue
            text = code
        out.append("\t" * level + text if text else "")
        dependency = next(iter(_dependencies(package, code)), None) if code and code not in ("---",) else None
        if dependency is not None:
            _show(_definition_file(*dependency), dependency[0], nested_comments, nested_comments, level + 1, out)


def flatten(value: Any) -> list[Any]:
    """The leaf values of a message in field order, arrays expanded (one CSV row)."""
    plain = to_plain(value)
    leaves: list[Any] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for item in node.values():
                walk(item)
        elif isinstance(node, list):
            for item in node:
                walk(item)
        else:
            leaves.append(node)

    walk(plain)
    return leaves
