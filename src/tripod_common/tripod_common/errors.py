"""The one exception of the interface contract (DESIGN.md section 8).

Every rejection of an incoming message, and every refusal to build an outgoing one, raises
`MessageError` with a machine-readable ``reason`` (one of `REASONS`), so that a node has a
single ``except MessageError as err`` path and counts rejections by ``err.reason``.
"""
from __future__ import annotations

REASONS = frozenset({
    "nonfinite",       # NaN or Inf in a numeric field
    "range",           # a finite value no quantity of the robot comes near (|x| > 1e6)
    "length",          # an array of the wrong length (or shape)
    "unknown_name",    # a joint/coordinate name outside the canonical set
    "missing_name",    # a canonical name absent from the message
    "duplicate_name",  # a name given twice
    "stamp",           # an invalid stamp, or one too old / too far in the future
    "quaternion",      # an orientation that is not a unit quaternion
    "value",           # any other malformed value (e.g. a non-numeric diagnostic)
})


class MessageError(ValueError):
    """A message that breaks the contract; ``reason`` is one of `REASONS`, ``field`` the field."""

    def __init__(self, reason: str, message: str, *, field: str = ""):
        if reason not in REASONS:
            raise ValueError(
                f"MessageError reason must be one of {sorted(REASONS)}, got {reason!r}")
        super().__init__(f"[{reason}] {message}")
        self.reason = reason
        self.field = field
