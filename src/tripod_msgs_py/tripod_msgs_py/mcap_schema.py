"""Schemas for rosbag2-compatible MCAP (DESIGN.md section 7, issue 6).

An MCAP channel of the ``ros2`` profile names its schema ``pkg/msg/Name`` and stores, with
encoding ``ros2msg``, the *complete* message definition: the type's own ``.msg`` text first,
then every type it uses (recursively, each once, depth first in field order), each preceded by
a line of 80 ``=`` and a line ``MSG: pkg/Name`` (rosbag2 docs/message_definition_encoding.md;
the convention rosbag2_storage_mcap and ROS 1 gendeps write, which mcap-ros2-support and
rosbags read).

The ``.msg`` files are looked up in ``<prefix>/share/<pkg>/msg/`` for every prefix on
``AMENT_PREFIX_PATH`` and every ancestor directory of the installed Python package (the
wheels put ``share/`` in the venv root, a ROS install in ``/opt/ros/<distro>``).
"""
from __future__ import annotations

import importlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring"})
_TYPE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(/msg)?/[A-Za-z][A-Za-z0-9_]*$")


class MessageDefinitionNotFound(LookupError):
    """A ``.msg`` file that is not installed where ROS puts it."""


@dataclass(frozen=True)
class Ros2MsgSchema:
    """An MCAP schema record: name ``pkg/msg/Name``, encoding ``ros2msg``, UTF-8 data."""

    name: str
    encoding: str
    data: bytes


def type_name(msg_type) -> str:
    """``pkg/msg/Name`` of a generated message class or instance (e.g. sensor_msgs/msg/Imu)."""
    cls = msg_type if isinstance(msg_type, type) else type(msg_type)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] != "msg":
        raise ValueError(f"{cls!r} is not a generated ROS 2 message class (module "
                         f"{cls.__module__!r}, expected '<pkg>.msg...')")
    return f"{parts[0]}/msg/{cls.__name__}"


def _split(name: str) -> tuple[str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> ('pkg', 'Name')."""
    if not _TYPE_NAME.match(name):
        raise ValueError(f"message type name must be 'pkg/msg/Name' or 'pkg/Name', got {name!r}")
    parts = name.split("/")
    return parts[0], parts[-1]


def _search_prefixes(pkg: str) -> list[Path]:
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    try:
        module = importlib.import_module(pkg)
    except ImportError:
        module = None
    if module is not None and getattr(module, "__file__", None):
        prefixes.extend(Path(module.__file__).resolve().parents)
    seen, out = set(), []
    for p in prefixes:
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


def find_msg_file(name: str) -> Path:
    """Path of the installed ``.msg`` of ``pkg/msg/Name``; `MessageDefinitionNotFound` listing
    the places searched otherwise."""
    pkg, msg = _split(name)
    prefixes = _search_prefixes(pkg)
    for prefix in prefixes:
        path = prefix / "share" / pkg / "msg" / f"{msg}.msg"
        if path.is_file():
            return path
    raise MessageDefinitionNotFound(
        f"{pkg}/msg/{msg}.msg not found under share/{pkg}/msg of any of "
        f"{[str(p) for p in prefixes] or 'no prefixes'}; is the package {pkg!r} installed "
        f"(ros-jazzy-{pkg.replace('_', '-')} wheel or a sourced ROS 2 workspace)?")


def msg_dependencies(pkg: str, text: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text as ``pkg/Name``, in field order, once each.

    Unqualified names refer to ``pkg`` itself; array suffixes (``[]``, ``[N]``, ``[<=N]``) and
    string bounds (``string<=N``) are stripped; constants (``TYPE NAME=value``) are primitive.
    """
    deps: list[str] = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = re.sub(r"\[.*\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            dep_pkg, dep_name = _split(base)
        elif base == "Header":
            dep_pkg, dep_name = "std_msgs", "Header"  # legacy alias, as rosidl accepts it
        else:
            dep_pkg, dep_name = pkg, base
        dep = f"{dep_pkg}/{dep_name}"
        if dep not in deps:
            deps.append(dep)
    return deps


def _read(name: str) -> str:
    text = find_msg_file(name).read_text(encoding="utf-8")
    return text if text.endswith("\n") else text + "\n"


def message_definition(msg_type) -> str:
    """Complete ``ros2msg`` definition of a message class, instance or ``pkg/msg/Name`` string."""
    name = msg_type if isinstance(msg_type, str) else type_name(msg_type)
    pkg, msg = _split(name)
    root = f"{pkg}/{msg}"
    parts = [_read(name)]
    seen = {root}
    stack = list(reversed(msg_dependencies(pkg, parts[0])))
    while stack:  # depth first, in field order
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = _read(dep)
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{text}")
        dep_pkg = dep.split("/")[0]
        stack.extend(reversed([d for d in msg_dependencies(dep_pkg, text) if d not in seen]))
    return "".join(parts)


def ros2msg_schema(msg_type) -> Ros2MsgSchema:
    """The MCAP schema record of a message type (class, instance or ``pkg/msg/Name``)."""
    name = msg_type if isinstance(msg_type, str) else type_name(msg_type)
    pkg, msg = _split(name)
    return Ros2MsgSchema(name=f"{pkg}/msg/{msg}", encoding=SCHEMA_ENCODING,
                         data=message_definition(name).encode("utf-8"))
