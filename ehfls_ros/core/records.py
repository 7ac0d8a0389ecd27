"""The records one sample of the loop passes along (a reading, the disturbance cylinder's
motion, the controller's input): plain classes with typed fields.

Compiled (core/__init__.NATIVE_MODULES), a record is a C struct built by a C call and its
fields are unboxed doubles; a NamedTuple's constructor runs as interpreted Python and boxes
every field, which cost more than the plant's integration (docs/performance.md). Records
have value semantics for the code that compares them (tests, the protocols): equal to a
record of the same class with equal fields (NaN equal to NaN, as a recorded value is), a
repr field by field, and the NamedTuple API they replace (``_fields``, ``_replace``,
``_asdict``); not a tuple's (no indexing, unpacking or hashing). A record is not to be
changed once built: the loop writes its trace from the sample after the law has seen it, and
unlike a NamedTuple's, a field here takes an assignment without complaint (``_replace``
gives a changed copy).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from librt.vecs import vec
from mypy_extensions import mypyc_attr


def doubles(values: Any) -> vec[float]:
    """An array's values (float64) as an unboxed vec, copied from its buffer: a block of
    1000 in 0.6 us, against 24 us through ``tolist()`` (a Python float made and unboxed per
    value; timeit here). The same values to the bit."""
    return vec[float](np.ascontiguousarray(values, dtype=np.float64))


@mypyc_attr(acyclic=True)  # (the records' classes are: they hold floats and records)
class SampleRecord:
    """Value semantics over ``_fields``, the subclass's fields in their constructor's order."""

    _fields: ClassVar[tuple[str, ...]] = ()

    def values(self) -> tuple[Any, ...]:
        return tuple([getattr(self, name) for name in self._fields])

    def _replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` (field: value) applied."""
        unknown = set(changes) - set(self._fields)
        if unknown:
            raise TypeError(f"{type(self).__name__} has no field {sorted(unknown)[0]!r}")
        return type(self)(*[changes.get(name, getattr(self, name)) for name in self._fields])

    def _asdict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self._fields}

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return False
        assert isinstance(other, SampleRecord)
        return all(a == b or (a != a and b != b)
                   for a, b in zip(self.values(), other.values()))

    def __ne__(self, other: object) -> bool:
        return not self == other

    def __repr__(self) -> str:
        inner = ", ".join(f"{name}={getattr(self, name)!r}" for name in self._fields)
        return f"{type(self).__name__}({inner})"
