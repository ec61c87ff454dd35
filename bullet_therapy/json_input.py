"""JSON text to Python values with every number bounded BEFORE it is converted (issue 21).

``json.loads`` turns a 400-digit integer into a Python int, which the first ``float()`` of a
reader then fails on with an ``OverflowError`` (a traceback, not a refusal); ``1e400`` becomes
``inf``; an integer of 5,000 digits is refused by the interpreter with a message that names no
field. `loads_bounded` gives the number hooks of ``json.loads`` the text of each number and
refuses:

- an integer of more than `MAX_INT_DIGITS` (15) digits;
- a number (integer or not) whose magnitude exceeds `MAX_MAGNITUDE` (1e15), or that overflows
  to infinity;
- ``NaN``, ``Infinity`` and ``-Infinity``, which are not JSON.

No file the program reads needs more: angles and times are below 1e5, seeds are 32-bit
(below 4.3e9), and 1e15 is still exact as a float64 integer. The refusal names the field as a
path into the document (``response.gain``, ``clouds[0].intensity``), so that a reader can say
``<file>: <field>: <what>`` in one line.

Pure: no I/O beyond parsing the string.

>>> loads_bounded('{"a": [1, 2.5]}')
{'a': [1, 2.5]}
>>> try:
...     loads_bounded('{"response": {"gain": ' + '9' * 400 + '}}')
... except NumberOutOfBounds as e:
...     print(e.field, '|', e.what)
response.gain | an integer of 400 digits (at most 15 here)
"""

from __future__ import annotations

import json
import math

__all__ = ["MAX_INT_DIGITS", "MAX_MAGNITUDE", "NumberOutOfBounds", "loads_bounded"]

#: Most digits an integer in an input JSON file may have.
MAX_INT_DIGITS = 15
#: Largest magnitude of any number in an input JSON file.
MAX_MAGNITUDE = 1e15


class NumberOutOfBounds(ValueError):
    """A number a reader must not convert: ``field`` (a path into the document, ``"(top
    level)"`` for a bare number) and ``what`` (why, with the bound)."""

    def __init__(self, field, what):
        super().__init__(f"{field}: {what}")
        self.field = field
        self.what = what


class _Refused:
    """Stands in for a refused number while the parser runs (the hook cannot know where it
    is); `_find_refused` then names its place."""

    __slots__ = ("what",)

    def __init__(self, what):
        self.what = what


def _int(text):
    digits = len(text) - (text[0] == "-")
    if digits > MAX_INT_DIGITS:
        return _Refused(f"an integer of {digits:,} digits (at most {MAX_INT_DIGITS} here)")
    v = int(text)
    if abs(v) > MAX_MAGNITUDE:
        return _Refused(f"{text} is beyond +-{MAX_MAGNITUDE:.0e}")
    return v


def _float(text):
    v = float(text)            # never raises for JSON's number syntax; overflows to +-inf
    if not math.isfinite(v):
        return _Refused(f"a number too large to represent ({text[:24]}{'...' if len(text) > 24 else ''})")
    if abs(v) > MAX_MAGNITUDE:
        return _Refused(f"{text[:24]} is beyond +-{MAX_MAGNITUDE:.0e}")
    return v


def _constant(name):
    return _Refused(f"{name} is not a JSON number")


def _find_refused(data):
    """(path, _Refused) of the first refused number in document order, or None."""
    stack = [("", data)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, _Refused):
            return path or "(top level)", v
        if isinstance(v, dict):
            items = [(f"{path}.{k}" if path else str(k), x) for k, x in v.items()]
        elif isinstance(v, list):
            items = [(f"{path}[{i}]", x) for i, x in enumerate(v)]
        else:
            continue
        stack.extend(reversed(items))
    return None


def loads_bounded(text):
    """``json.loads(text)``, refusing out-of-bounds numbers (module docstring) with
    `NumberOutOfBounds`; ``json.JSONDecodeError`` and ``RecursionError`` as ``json.loads``."""
    data = json.loads(text, parse_int=_int, parse_float=_float, parse_constant=_constant)
    bad = _find_refused(data)
    if bad is not None:
        raise NumberOutOfBounds(bad[0], bad[1].what)
    return data
