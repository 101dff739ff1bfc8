"""ROS parameters to frozen config dataclasses, and back (STYLE.md conventions 4 and 5).

Pure: the nodes hand in the flat ``{name: value}`` dict of the parameters they were started
with (``--params-file`` or ``-p``); this module checks names and types and builds the
dataclasses, whose ``__post_init__`` checks the values. Every error is a `ParameterError`
naming the node, the parameter and the rule, so a node refuses to start with a clear message.

A node's configuration is a set of sections: ``{"": SimConfig, "noise": SensorSpec}`` reads
``seed`` into SimConfig and ``noise.encoder_position_std_rad`` into SensorSpec (a params file
writes the latter as ``noise: {encoder_position_std_rad: ...}``).
"""
from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import yaml

# Parameters every rclpy node accepts that belong to no section of ours.
ROS_BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


class ParameterError(ValueError):
    """A parameter that is unknown, of the wrong type, or breaks its rule."""


def _is_float_seq(tp) -> bool:
    args = typing.get_args(tp)
    return typing.get_origin(tp) in (tuple, list) and bool(args) and args[0] is float


def _coerce(node: str, name: str, value, tp):
    """Bring a YAML/ROS value to the field's type: ints where floats are due, lists to tuples."""
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{node}: parameter '{name}' must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{node}: parameter '{name}' must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"{node}: parameter '{name}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParameterError(f"{node}: parameter '{name}' must be a string, got {value!r}")
        return value
    if _is_float_seq(tp):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            raise ParameterError(
                f"{node}: parameter '{name}' must be an array of numbers, got the scalar {value!r}")
        try:
            return tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise ParameterError(
                f"{node}: parameter '{name}' must be an array of numbers, got {value!r}") from None
    if typing.get_origin(tp) in (tuple, list):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise ParameterError(f"{node}: parameter '{name}' must be an array, got {value!r}")
        return tuple(value)
    return value


def field_types(cls) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _defaults(prefix: str, cls) -> dict[str, typing.Any]:
    out = {}
    inst = cls()
    for name, tp in field_types(cls).items():
        if dataclasses.is_dataclass(tp):  # nested section: its fields get a dotted prefix
            out.update(_defaults(_join(prefix, name), tp))
            continue
        v = getattr(inst, name)
        out[_join(prefix, name)] = list(v) if isinstance(v, tuple) else v
    return out


def defaults_as_parameters(sections: dict[str, type]) -> dict[str, typing.Any]:
    """Flat ``{parameter name: default}`` of every section, in ROS parameter types."""
    out = {}
    for prefix, cls in sections.items():
        out.update(_defaults(prefix, cls))
    return out


def _build(node: str, prefix: str, cls, params: dict):
    kwargs = {}
    for name, tp in field_types(cls).items():
        full = _join(prefix, name)
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(node, full, tp, params)
        elif full in params:
            kwargs[name] = _coerce(node, full, params[full], tp)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        where = f" (in parameter section '{prefix}')" if prefix else ""
        raise ParameterError(f"{node}: {exc}{where}") from exc


def build_sections(node: str, sections: dict[str, type], params: dict[str, typing.Any]) -> dict:
    """Instantiate each section's dataclass (nested dataclass fields included) from the flat
    parameter dict.

    Unknown names raise (a misspelt gain must not fall back to its default silently);
    missing names take the dataclass default.
    """
    known = set(defaults_as_parameters(sections)) | ROS_BUILTIN_PARAMETERS
    unknown = sorted(set(params) - known)
    if unknown:
        raise ParameterError(
            f"{node}: unknown parameter(s) {', '.join(unknown)}; known parameters are "
            f"{', '.join(sorted(known - ROS_BUILTIN_PARAMETERS))}")
    return {prefix: _build(node, prefix, cls, params) for prefix, cls in sections.items()}


def read_params(source, node: str) -> dict[str, typing.Any]:
    """The flat parameters (dotted names, as rclpy names them) that ``node`` gets from a ROS 2
    params file: its ``/**`` entry, then its own (which wins), like rcl merges them.

    ``source``: a file path, its parsed document, or a mapping of the parameters themselves.
    Raises ParameterError for a missing or malformed file.
    """
    where = "parameters"
    if isinstance(source, (str, Path)):
        path = Path(source)
        where = str(path)
        if not path.is_file():
            raise ParameterError(f"{node}: parameter file {path} does not exist")
        try:
            source = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ParameterError(f"{node}: parameter file {path} is not valid YAML: {exc}") \
                from exc
    if not isinstance(source, dict):
        raise ParameterError(f"{node}: {where} must map node names to parameters")
    entries = [k for k, v in source.items() if isinstance(v, dict) and "ros__parameters" in v]
    if not entries:  # already the parameters
        return _flatten(source)
    flat: dict[str, typing.Any] = {}
    for key in ("/**", f"/**/{node}", node, f"/{node}"):  # /**/node: in any namespace
        if key in entries:
            rp = source[key]["ros__parameters"]
            if not isinstance(rp, dict):
                raise ParameterError(f"{node}: {where}: '{key}' needs a 'ros__parameters' mapping")
            flat.update(_flatten(rp))
    return flat


def load_config(source, node: str, sections: dict[str, type], *,
                ignore_unknown: bool = False) -> dict:
    """`read_params` then `build_sections`: the validated configs of a params file.

    ``ignore_unknown`` drops parameters of no section (a file shared by several readers)."""
    params = read_params(source, node)
    if ignore_unknown:
        known = set(defaults_as_parameters(sections))
        params = {k: v for k, v in params.items() if k in known}
    return build_sections(node, sections, params)


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, name))
        else:
            out[name] = v
    return out


def finite_positive(name: str, value) -> None:
    """Raise ValueError unless value is a finite number > 0 (gains, rates, periods, scales)."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                       and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def finite_nonnegative(name: str, value) -> None:
    """Raise ValueError unless value is a finite number >= 0 (times, standard deviations)."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                       and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


class LiveParameters:
    """A node's parameters as they stand and the changes it takes while running (issue 30).

    Pure: the node's on-set-parameters callback hands each requested change ``{name: value}``
    to `propose`, which answers "" (accepted) or the reason it is refused: a name outside
    ``live`` (what cannot change at run time: topic names, the law, the scenario, rates the
    run was planned on), or values that ``build`` (the flat parameters to the node's config,
    as at start) refuses with its ValueError, whose text is the reason. What an accepted
    change builds waits in `take` for the node's next period, so a change never lands in
    the middle of one. The ROS built-ins (``use_sim_time``) are rclpy's and always accepted.
    """

    def __init__(self, node: str, values: dict[str, typing.Any], build, live, *,
                 live_what: str):
        self.node = node
        self.values = dict(values)  # every parameter as it stands (accepted changes in)
        self.live = frozenset(live)
        self._build = build
        self._live_what = live_what  # what the refusal says does change live (a phrase)
        self._pending = None
        self.accepted = 0  # changes accepted (each request counts once)
        self.refused = 0

    def propose(self, changes: dict[str, typing.Any]) -> str:
        """"" if ``changes`` are taken (then `take` returns what they build), else why not."""
        fixed = sorted(n for n in changes if n not in self.live
                       and n not in ROS_BUILTIN_PARAMETERS)
        if fixed:
            self.refused += 1
            return (f"{self.node}: {', '.join(fixed)} cannot change at run time "
                    f"({self._live_what}); restart the node with the new value")
        values = {**self.values, **changes}
        if any(n in self.live for n in changes):
            try:
                built = self._build(values)
            except ValueError as exc:  # ParameterError included: names node and parameter
                self.refused += 1
                return str(exc)
            self._pending = built
        self.values = values
        self.accepted += 1
        return ""

    def as_counters(self) -> dict[str, int]:
        return {"parameter_changes": self.accepted, "parameter_changes_refused": self.refused}

    def take(self):
        """What the changes accepted since the last call build (None: nothing changed)."""
        built, self._pending = self._pending, None
        return built
