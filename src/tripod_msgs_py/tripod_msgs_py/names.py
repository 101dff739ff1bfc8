"""Canonical names used in every message (DESIGN.md section 2) and index helpers.

The names are re-exported from `tripod_description` (the single source of truth, checked
against the MJCF by `RobotModel.load`), never redefined here.

COORDINATES [18]: base_x base_y base_z base_roll base_pitch base_yaw leg1_hip_yaw ... arm_joint3.
ACTUATED_JOINTS [12]: the leg and arm joints, COORDINATES[6:18].
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from tripod_common.errors import MessageError
from tripod_description.robot_model import (
    ACTUATED,
    ACTUATED_JOINTS,
    BASE,
    BASE_COORDINATES,
    COORDINATES,
    NQ,
    NU,
)

__all__ = [
    "ACTUATED", "ACTUATED_JOINTS", "BASE", "BASE_COORDINATES", "COORDINATES", "NQ", "NU",
    "COORDINATE_INDEX", "ACTUATED_INDEX", "coordinate_index", "actuated_index",
    "canonical_permutation",
]

COORDINATE_INDEX: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(COORDINATES)})
ACTUATED_INDEX: Mapping[str, int] = MappingProxyType(
    {n: i for i, n in enumerate(ACTUATED_JOINTS)})


def coordinate_index(name: str) -> int:
    """Index of ``name`` in q [18]; KeyError naming the valid names otherwise."""
    try:
        return COORDINATE_INDEX[name]
    except KeyError:
        raise KeyError(f"unknown coordinate {name!r}; expected one of {COORDINATES}") from None


def actuated_index(name: str) -> int:
    """Index of ``name`` in the actuated vector tau [12]; KeyError otherwise."""
    try:
        return ACTUATED_INDEX[name]
    except KeyError:
        raise KeyError(f"unknown actuated joint {name!r}; expected one of {ACTUATED_JOINTS}") \
            from None


def canonical_permutation(names: Sequence[str], canonical: Sequence[str]) -> np.ndarray:
    """Indices ``p`` [len(canonical)] with ``values[p]`` in canonical order.

    ``names`` is the order a message uses; any order of exactly the canonical names is
    accepted. Raises `MessageError` with reason ``duplicate_name``, ``unknown_name`` or
    ``missing_name`` (checked in that order).
    """
    names = list(names)
    position = {}
    for i, n in enumerate(names):
        if n in position:
            raise MessageError("duplicate_name", f"name {n!r} appears twice in {names}",
                               field="name")
        position[n] = i
    canonical_set = set(canonical)
    unknown = [n for n in names if n not in canonical_set]
    if unknown:
        raise MessageError("unknown_name", f"unknown names {unknown}; expected {tuple(canonical)}",
                           field="name")
    missing = [n for n in canonical if n not in position]
    if missing:
        raise MessageError("missing_name", f"missing names {missing}; expected {tuple(canonical)}",
                           field="name")
    return np.fromiter((position[n] for n in canonical), dtype=np.intp, count=len(canonical))
