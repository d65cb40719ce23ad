"""Checks a message's ``validate()`` is made of: shapes, dtypes, sizes, ranges, finite numbers.

Each helper raises :class:`~usar_swarm.base.codec.DecodeError` with the drop reason as its
first argument, so :func:`~usar_swarm.base.codec.decode` counts the message under that reason:

- ``dtype``: an array of the wrong kind of number (or not a number at all);
- ``shape``: an array of the wrong rank or length, or lengths that do not match each other;
- ``size``: more elements, entries or bytes than the schema allows;
- ``nonfinite``: a NaN or an infinity where a number must be finite;
- ``range``: a number outside its range (a negative count, a sequence number beyond
  :data:`MAX_SEQ`, a probability above 1);
- ``value``: anything else that breaks the schema (an unknown mode, a list where a map must be).

Array checks work on whole arrays (one numpy reduction per check), never element by element:
they run on every scan.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from usar_swarm.base.codec import DecodeError

MAX_SEQ = 2**53  # sequence numbers, ticks, counters: exact in a float64, far beyond any run
MAX_TIME_S = 1e9  # sim seconds (about 30 years)
MAX_COORD_M = 1e6  # positions
MAX_NAME = 64  # characters of a robot name or a short tag
MAX_ITEMS = 4096  # entries of a list or map field
MAX_DEPTH = 8  # nesting of a free-form map
MAX_BYTES = 64 * 2**20  # bytes of one blob


def fail(reason: str, detail: str) -> DecodeError:
    return DecodeError(reason, detail)


def number(
    name: str, value: Any, *, lo: float = -math.inf, hi: float = math.inf, finite: bool = True
) -> float:
    """A finite float (or int) within [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail("value", f"{name}: {type(value).__name__} where a number is expected")
    if finite and not math.isfinite(value):
        raise fail("nonfinite", f"{name}: {value}")
    if not lo <= value <= hi:
        raise fail("range", f"{name}: {value} outside [{lo}, {hi}]")
    return float(value)


def stamp(name: str, value: Any) -> float:
    """A sim time: finite, in [0, MAX_TIME_S]."""
    return number(name, value, lo=0.0, hi=MAX_TIME_S)


def integer(name: str, value: Any, *, lo: int = 0, hi: int = MAX_SEQ) -> int:
    """An int within [lo, hi] (a sequence number, a tick, a count by default)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail("value", f"{name}: {type(value).__name__} where an int is expected")
    if not lo <= value <= hi:
        raise fail("range", f"{name}: {value} outside [{lo}, {hi}]")
    return value


def robot_header(msg: Any, *, seq: bool = True) -> None:
    """A robot's stamped message: its ``robot`` name, ``stamp``, ``seq`` (unless ``seq`` is
    False) and ``episode``."""
    text("robot", msg.robot)
    stamp("stamp", msg.stamp)
    if seq:
        integer("seq", msg.seq)
    integer("episode", msg.episode)


def text(
    name: str, value: Any, *, max_len: int = MAX_NAME, choices: Sequence[str] | None = None
) -> str:
    """A non-empty string of at most ``max_len`` characters (one of ``choices`` when given)."""
    if not isinstance(value, str):
        raise fail("value", f"{name}: {type(value).__name__} where a string is expected")
    if not value or len(value) > max_len:
        raise fail("size", f"{name}: {len(value)} characters (1..{max_len})")
    if choices is not None and value not in choices:
        raise fail("value", f"{name}: {value!r} not one of {list(choices)}")
    return value


def names(name: str, value: Any, *, max_items: int = MAX_ITEMS, unique: bool = True) -> list:
    """A list of robot names (strings), distinct when ``unique``."""
    if not isinstance(value, list):
        raise fail("value", f"{name}: {type(value).__name__} where a list is expected")
    if len(value) > max_items:
        raise fail("size", f"{name}: {len(value)} entries (at most {max_items})")
    for k, v in enumerate(value):
        text(f"{name}[{k}]", v)
    if unique and len(set(value)) != len(value):
        raise fail("value", f"{name}: repeated names")
    return value


def numbers(name: str, value: Any, *, length: int, bound: float = MAX_COORD_M) -> list:
    """A list of ``length`` finite numbers, each within ±``bound``."""
    if not isinstance(value, (list, tuple)):
        raise fail("value", f"{name}: {type(value).__name__} where a list is expected")
    if len(value) != length:
        raise fail("shape", f"{name}: {len(value)} numbers, expected {length}")
    for k, v in enumerate(value):
        number(f"{name}[{k}]", v, lo=-bound, hi=bound)
    return list(value)


def blob(name: str, value: Any, *, max_bytes: int = MAX_BYTES) -> bytes:
    if not isinstance(value, bytes):
        raise fail("value", f"{name}: {type(value).__name__} where bytes are expected")
    if len(value) > max_bytes:
        raise fail("size", f"{name}: {len(value)} bytes (at most {max_bytes})")
    return value


def array(
    name: str,
    value: Any,
    *,
    kind: str,
    shape: Sequence[int | None],
    max_size: int = 2**24,
    finite: bool = True,
    lo: float | None = None,
    hi: float | None = None,
) -> np.ndarray:
    """A numpy array whose dtype kind is one of ``kind`` (``f`` float, ``i``/``u`` ints,
    ``b`` bool), of rank ``len(shape)`` with the given lengths (None: any), at most
    ``max_size`` elements; float arrays finite unless ``finite`` is False; values within
    [lo, hi] when given."""
    if not isinstance(value, np.ndarray):
        raise fail("value", f"{name}: {type(value).__name__} where an array is expected")
    if value.dtype.kind not in kind:
        raise fail("dtype", f"{name}: dtype {value.dtype.str}, expected kind {kind!r}")
    if value.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(value.shape, shape, strict=True)
    ):
        raise fail("shape", f"{name}: shape {list(value.shape)}, expected {list(shape)}")
    if value.size > max_size:
        raise fail("size", f"{name}: {value.size} elements (at most {max_size})")
    if value.size:
        if finite and value.dtype.kind == "f" and value.dtype.itemsize <= 8:
            _finite_floats(name, value, lo, hi)
        else:
            _values(name, value, lo, hi, finite=finite)
    return value


SMALL_ARRAY = 16  # elements checked as Python floats: below this numpy's per-call cost dominates


def _values(
    name: str, value: np.ndarray, lo: float | None, hi: float | None, *, finite: bool
) -> None:
    """The finiteness and range checks of :func:`array`, one numpy reduction each."""
    if finite and value.dtype.kind == "f" and not np.isfinite(value).all():
        raise fail("nonfinite", f"{name}: NaN or infinity")
    if lo is not None and value.min() < lo:
        raise fail("range", f"{name}: a value below {lo}")
    if hi is not None and value.max() > hi:
        raise fail("range", f"{name}: a value above {hi}")


def _finite_floats(name: str, value: np.ndarray, lo: float | None, hi: float | None) -> None:
    """:func:`_values` of a float array that must be finite, with the same verdicts, cheaper:
    a few elements as Python floats (exact: float16/32/64 convert without rounding), a large
    array with both bounds by its min and max alone (a NaN or an infinity makes one of them
    nonfinite, since numpy's min and max propagate NaN)."""
    if value.size <= SMALL_ARRAY:
        vals = value.ravel().tolist()
        if not all(map(math.isfinite, vals)):
            raise fail("nonfinite", f"{name}: NaN or infinity")
        if lo is not None and min(vals) < lo:
            raise fail("range", f"{name}: a value below {lo}")
        if hi is not None and max(vals) > hi:
            raise fail("range", f"{name}: a value above {hi}")
        return
    if lo is None or hi is None:
        _values(name, value, lo, hi, finite=True)
        return
    low, high = float(value.min()), float(value.max())
    if not (math.isfinite(low) and math.isfinite(high)):
        raise fail("nonfinite", f"{name}: NaN or infinity")
    if low < lo:
        raise fail("range", f"{name}: a value below {lo}")
    if high > hi:
        raise fail("range", f"{name}: a value above {hi}")


def counts(name: str, value: Any, *, nullable: bool = False) -> Mapping | None:
    """A map name -> non-negative int (sequence numbers per robot, packets per peer)."""
    if value is None and nullable:
        return None
    if not isinstance(value, dict):
        raise fail("value", f"{name}: {type(value).__name__} where a map is expected")
    if len(value) > MAX_ITEMS:
        raise fail("size", f"{name}: {len(value)} entries (at most {MAX_ITEMS})")
    for k, v in value.items():
        text(f"{name} key", k)
        integer(f"{name}[{k}]", v)
    return value


def tree(name: str, value: Any, *, finite: bool = True, depth: int = 0) -> int:
    """A free-form value of maps, lists and scalars: string keys, at most :data:`MAX_DEPTH`
    deep, :data:`MAX_ITEMS` entries per container; with ``finite`` every float finite and
    every int within ±:data:`MAX_SEQ`. Returns the number of entries walked (bounded, since
    the payload itself is)."""
    if depth > MAX_DEPTH:
        raise fail("size", f"{name}: nested deeper than {MAX_DEPTH}")
    if isinstance(value, dict):
        if len(value) > MAX_ITEMS:
            raise fail("size", f"{name}: {len(value)} entries (at most {MAX_ITEMS})")
        n = 0
        for k, v in value.items():
            if not isinstance(k, str):
                raise fail("value", f"{name}: key {k!r} is not a string")
            n += 1 + tree(f"{name}.{k}", v, finite=finite, depth=depth + 1)
        return n
    if isinstance(value, list):
        if len(value) > MAX_ITEMS:
            raise fail("size", f"{name}: {len(value)} entries (at most {MAX_ITEMS})")
        return sum(1 + tree(f"{name}[]", v, finite=finite, depth=depth + 1) for v in value)
    if finite and isinstance(value, float) and not math.isfinite(value):
        raise fail("nonfinite", f"{name}: {value}")
    if finite and isinstance(value, int) and not isinstance(value, bool):
        if not -MAX_SEQ <= value <= MAX_SEQ:
            raise fail("range", f"{name}: {value} beyond ±2**53")
    if isinstance(value, np.ndarray):
        raise fail("value", f"{name}: an array inside a map")
    return 0


class SeqWindow:
    """Sequence numbers within a window of the sender's last: a receiver accepts ``seq`` when
    ``last - behind < seq <= last + ahead`` (``last`` starts at ``start``; ``behind`` 0: only
    newer ones), and then moves ``last`` up to it. So one message with a huge number cannot
    make every later, real one look stale."""

    def __init__(self, *, ahead: int, behind: int = 0, start: int = 0) -> None:
        self.ahead = ahead
        self.behind = behind
        self.last = start

    def accepts(self, seq: int) -> bool:
        return self.last - self.behind < seq <= self.last + self.ahead

    def take(self, seq: int) -> bool:
        """True (and ``last`` moved up) when ``seq`` is within the window."""
        if not self.accepts(seq):
            return False
        self.last = max(self.last, seq)
        return True
