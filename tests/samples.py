"""Deterministic sample values for any ROS message, field by field, from a seed.

Two processes that share a seed build equal messages, so a message's journey between them can
be checked field by field without writing each type's values by hand.
"""
from __future__ import annotations

import random
from typing import Any

from rosidl_parser import definition as idl

_INT_RANGES = {
    "int8": (-128, 127), "uint8": (0, 255), "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1), "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1), "byte": (0, 255), "char": (0, 255), "octet": (0, 255),
}


def _scalar(slot: idl.AbstractType, rng: random.Random) -> Any:
    if isinstance(slot, idl.BasicType):
        name = slot.typename
        if name == "boolean":
            return rng.random() < 0.5
        if name in ("float", "double"):
            # Values exact in float32 too, so float32 fields compare equal after the trip.
            return rng.randint(-(2**20), 2**20) / 1024.0
        if name == "octet":
            return bytes([rng.randint(0, 255)])
        low, high = _INT_RANGES.get(name.replace("unsigned ", "u").replace("long long", "int64"), (0, 100))
        return rng.randint(low, high)
    if isinstance(slot, (idl.AbstractString, idl.AbstractWString)):
        return "".join(rng.choice("abcdefghij KLMNOP,:\"'-_") for _ in range(rng.randint(0, 12)))
    if isinstance(slot, idl.NamespacedType):
        return sample_message(_import_namespaced(slot), rng)
    raise TypeError(f"no sample for slot type {slot!r}")


def _import_namespaced(slot: idl.NamespacedType) -> type:
    import importlib

    module = importlib.import_module(".".join(slot.namespaces))
    return getattr(module, slot.name)


def sample_message(msg_class: type, rng: random.Random | int) -> Any:
    """A message of ``msg_class`` with every field set from ``rng`` (or a seed)."""
    rng = random.Random(rng) if isinstance(rng, int) else rng
    msg = msg_class()
    for field, slot in zip(msg.get_fields_and_field_types(), msg_class.SLOT_TYPES):
        if isinstance(slot, idl.Array):
            value = [_scalar(slot.value_type, rng) for _ in range(slot.size)]
        elif isinstance(slot, idl.AbstractSequence):
            upper = slot.maximum_size if isinstance(slot, idl.BoundedSequence) else 5
            value = [_scalar(slot.value_type, rng) for _ in range(rng.randint(0, upper))]
        else:
            value = _scalar(slot, rng)
        if isinstance(slot, (idl.Array, idl.AbstractSequence)) and isinstance(slot.value_type, idl.BasicType):
            if slot.value_type.typename == "octet":
                value = b"".join(value)
        setattr(msg, field, value)
    return msg


def differences(expected: Any, actual: Any, path: str = "") -> list[str]:
    """Fields where two messages differ, as 'path: expected != actual' lines."""
    if hasattr(expected, "get_fields_and_field_types"):
        out: list[str] = []
        for field in expected.get_fields_and_field_types():
            out += differences(getattr(expected, field), getattr(actual, field), f"{path}.{field}" if path else field)
        return out
    if hasattr(expected, "__len__") and not isinstance(expected, (str, bytes)):
        if len(expected) != len(actual):
            return [f"{path}: length {len(expected)} != {len(actual)}"]
        out = []
        for i, (e, a) in enumerate(zip(expected, actual)):
            out += differences(e, a, f"{path}[{i}]")
        return out
    return [] if expected == actual else [f"{path}: {expected!r} != {actual!r}"]
