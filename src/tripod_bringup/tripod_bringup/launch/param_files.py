"""The check of every parameter file a run will pass, before any process starts (issue 25):
YAML syntax, then each node's own rules, built by the node's config dataclasses as the node
itself would; one line naming the file, the line or key and the rule.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from tripod_bringup.launch.planning import LaunchPlan
from tripod_common.params import ParameterError, build_sections, read_params


class _ParamsLoader(yaml.SafeLoader):
    """YAML as rcl reads a parameter file: a number with an exponent and no point (1e-3) is a
    float there, where YAML 1.1 (PyYAML) would read a string."""


_ParamsLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _check_controller(params: dict) -> None:
    """controller_node's own checks: its config, the scenario and the law's gains, split as
    the node splits them (tripod_controller.config.node_parameters)."""
    from tripod_controller.config import node_parameters
    node_parameters("controller_node", params)


def node_check(name: str):
    """The check a node makes of its parameters at start, as a function of the flat
    ``{name: value}`` dict: its config sections built by `build_sections` (the node's own
    SECTIONS), raising ParameterError."""
    if name == "controller_node":
        return _check_controller
    if name == "sim_node":
        from tripod_sim.sim_node import SECTIONS
    elif name == "estimator_node":
        from tripod_estimator.estimator_node import SECTIONS
    elif name == "recorder_node":
        from tripod_bringup.recording.recorder import RecorderConfig
        SECTIONS = {"": RecorderConfig}  # recorder_node's declare_config
    else:
        raise ValueError(f"no parameter check for {name}")
    return lambda params: build_sections(name, SECTIONS, params)


def _yaml_document(path: Path, where: str):
    """The parsed file and its composed node tree (for the lines of its keys); a
    ParameterError of one line for a file that is missing or not YAML."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"{where}: cannot read the parameter file ({exc.strerror})") from None
    try:
        return yaml.load(text, Loader=_ParamsLoader) or {}, yaml.compose(text, Loader=_ParamsLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        at = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context, since = getattr(exc, "context", None), getattr(exc, "context_mark", None)
        if context and since is not None and since is not mark:
            context += f" from line {since.line + 1}"
        raise ParameterError(f"{where}{at}: not valid YAML: {problem}"
                             + (f" ({context})" if context else "")) from None


def _key_lines(node, prefix: str | None = None, out=None) -> dict[str, int]:
    """{dotted parameter name: line} of a composed params file: the keys under every
    ``ros__parameters``, flattened as `read_params` flattens them (``prefix`` None: above
    them)."""
    out = {} if out is None else out
    if not isinstance(node, yaml.MappingNode):
        return out
    for k, v in node.value:
        key = str(k.value)
        if prefix is None:
            _key_lines(v, "" if key == "ros__parameters" else None, out)
        else:
            name = f"{prefix}.{key}" if prefix else key
            out[name] = k.start_mark.line + 1
            _key_lines(v, name, out)
    return out


def _named_key(message: str, keys) -> str:
    """The one of ``keys`` (dotted names) the message names first (a rule names its
    parameter before any list of the known ones), each by the longest tail of its dotted
    name the message has (a nested section's rule names it within its section); "" if
    none."""
    best = None
    for key in keys:
        parts = key.split(".")
        for n in range(len(parts), 0, -1):  # its longest dotted tail the message names
            m = re.search(rf"(?<![\w.]){re.escape('.'.join(parts[-n:]))}(?![\w])", message)
            if m:
                score = (m.start(), -n, key)
                best = score if best is None or score < best else best
                break
    return best[2] if best else ""


def check_parameter_files(p: LaunchPlan) -> None:
    """Every file each node of ``p`` will get, checked as the node will check it (issue 25):
    YAML syntax, then the node's rules on what the files give it, merged as rcl merges them
    (the ``/**`` entries, then the node's own; a later file wins). Raises ParameterError of
    one line naming the file (``--set`` for the launcher's own values), the line or the key,
    and the rule."""
    parsed: dict[Path, tuple] = {}
    for name, files in p.files.items():
        per_file = []
        for path in files:
            where = f"tripod-launch's own values for {name} (its options and --set)" \
                if path == p.own[name] else str(path)
            if path not in parsed:
                parsed[path] = _yaml_document(path, where)
            doc, tree = parsed[path]
            try:
                per_file.append((where, read_params(doc, name), tree))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        check, merged = node_check(name), {}
        for params in (f[1] for f in per_file):
            merged.update(params)
        try:
            check(merged)
            continue
        except ParameterError as exc:
            error = exc
        # the file that breaks it: the first after which the merged parameters fail
        merged = {}
        for where, params, tree in per_file:
            merged.update(params)
            try:
                check(merged)
            except ParameterError:
                break
        key = _named_key(str(error), list(params))
        line = _key_lines(tree).get(key) if key and tree is not None else None
        at = f":{line}" if line and not where.startswith("tripod-launch") else ""
        said = f" (key '{key}')" if key else ""
        raise ParameterError(f"{where}{at}{said}: {' '.join(str(error).split())}")
