"""Frozen dataclasses built on the control step's hot path without their ``__init__``."""

from __future__ import annotations

from typing import Any, TypeVar

T = TypeVar("T")


def assemble(cls: type[T], **fields: Any) -> T:
    """An instance of the frozen dataclass ``cls`` with exactly ``fields`` set.

    ``__init__`` and ``__post_init__`` are bypassed: no validation and no defaults, so
    every field must be given. For values that are right by construction (wbsafe's own
    kernels' outputs) on the per-step path, where a frozen dataclass's ``__init__``
    (one ``object.__setattr__`` per field) costs about 1 µs per ten fields. The tests
    check that every field of the objects built this way is set.
    """
    self = object.__new__(cls)
    self.__dict__.update(fields)
    return self
