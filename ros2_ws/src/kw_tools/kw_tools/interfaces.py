"""Message types by name: import, convert to plain data, and the ``ros2msg`` definition text.

rosidl_runtime_py is not available from PyPI, so this module does the little of it the tools
need, for any interface package installed in an ament prefix (the standard ones and kw_msgs).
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


def to_plain(value: Any) -> Any:
    """A message (or field value) as plain dicts, lists and scalars, in field order."""
    if hasattr(value, "get_fields_and_field_types"):
        return {field: to_plain(getattr(value, field)) for field in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        return [to_plain(item) for item in value]
    if isinstance(value, numpy.generic):
        return value.item()
    return value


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
