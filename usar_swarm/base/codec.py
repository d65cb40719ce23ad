"""One codec for every message: msgpack maps with a type tag and a schema version.

A message is a dataclass registered with :func:`message`. On the wire it is the msgpack map
``{"_t": <type>, "_v": <schema version>, <field>: <value>, ...}``; numpy arrays travel as
``{"nd": [dtype, shape, raw bytes]}`` so that decoding is a zero-copy ``np.frombuffer``.

:func:`decode` never raises on bad input: it returns ``None`` and counts the reason in a
:class:`DropCounter`, because a malformed network message must be dropped, never crash a process.
Beyond the basic types of its fields, a message class may declare a ``validate()`` method (the
schema's shapes, dtypes, sizes and ranges, with the helpers of ``usar_swarm.base.schema``); it
runs on every decode, so no subscriber sees a message that breaks its schema.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, TypeVar

import msgpack
import numpy as np
from typing_extensions import dataclass_transform

SCHEMA_VERSION = 1

_REGISTRY: dict[str, type] = {}
T = TypeVar("T")


@dataclass_transform(kw_only_default=True)
def message(name: str) -> Callable[[type[T]], type[T]]:
    """Register a dataclass as a wire message under ``name``.

    Fields are keyword-only, so a message is always built by name (``Clock(stamp=..., ...)``)
    and a type checker sees each field.
    """

    def wrap(cls: type[T]) -> type[T]:
        if name in _REGISTRY:
            raise ValueError(f"message type {name!r} registered twice")
        cls = dataclasses.dataclass(kw_only=True)(cls)
        fields = dataclasses.fields(cls)  # type: ignore[arg-type]
        cls._wire_name = name  # type: ignore[attr-defined]
        cls._wire_fields = tuple(f.name for f in fields)  # type: ignore[attr-defined]
        _REGISTRY[name] = cls
        return cls

    return wrap


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        raw = arr.data.cast("B") if arr.size else b""  # a memoryview of no bytes cannot cast
        return {"nd": [arr.dtype.str, list(arr.shape), raw]}
    if isinstance(obj, np.generic):
        return obj.item()
    if dataclasses.is_dataclass(obj) and hasattr(obj, "_wire_name"):
        return _to_map(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _object_hook(obj: dict[str, Any]) -> Any:
    nd = obj.get("nd") if len(obj) == 1 else None
    if nd is not None:
        dtype, shape, raw = nd
        return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape)
    return obj


def _to_map(msg: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"_t": msg._wire_name, "_v": SCHEMA_VERSION}
    for name in msg._wire_fields:
        out[name] = getattr(msg, name)
    return out


def encode(msg: Any) -> bytes:
    """Serialize a registered message."""
    return msgpack.packb(_to_map(msg), default=_default, use_bin_type=True)


class DecodeError(ValueError):
    """``args[0]`` is the drop reason (``malformed``, ``shape``, ``range``, ...), ``args[1]`` the
    detail."""


MAX_KEYS = 256  # distinct keys a DropCounter tells apart; more go under OTHER_KEY
OTHER_KEY = "<other>"
LOG_EVERY_S = 10.0  # at most one log line per reason (and per handler error) this often


class DropCounter:
    """Counts dropped messages by reason (``malformed``, ``version``, ``type``, ``shape``, ...),
    by key and reason where the receiver knows the key, and the exceptions handlers raised
    (by handler name). Logs to stderr at a rate limit: one line per reason per
    :data:`LOG_EVERY_S`, so a flood of bad messages cannot flood the log."""

    def __init__(self, *, label: str = "", log_every_s: float = LOG_EVERY_S) -> None:
        self.counts: Counter[str] = Counter()
        self.by_key: dict[str, Counter[str]] = {}
        self.handler_errors: Counter[str] = Counter()
        self.label = label
        self.log_every_s = log_every_s
        self._logged: dict[str, float] = {}

    def add(self, reason: str, *, key: str | None = None, detail: str = "") -> None:
        self.counts[reason] += 1
        if key is not None:
            if key not in self.by_key and len(self.by_key) >= MAX_KEYS:
                key = OTHER_KEY
            self.by_key.setdefault(key, Counter())[reason] += 1
        if detail or key is not None:
            where = f" on {key}" if key is not None else ""
            self._log(reason, f"dropped a message{where}: {reason} {detail}".rstrip())

    def add_error(self, handler: str, exc: BaseException) -> None:
        """A handler raised ``exc``: counted by handler name, logged at the rate limit."""
        self.handler_errors[handler] += 1
        self._log(f"error:{handler}", f"handler {handler} raised {type(exc).__name__}: {exc}")

    def _log(self, topic: str, line: str) -> None:
        now = time.monotonic()
        last = self._logged.get(topic)
        if last is not None and now - last < self.log_every_s:
            return
        self._logged[topic] = now
        n = self.handler_errors[topic[6:]] if topic.startswith("error:") else self.counts[topic]
        prefix = f"{self.label}: " if self.label else ""
        print(f"{prefix}{line[:300]} ({n} so far)", file=sys.stderr, flush=True)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        return dict(self.counts)

    def by_key_dict(self) -> dict[str, dict[str, int]]:
        return {k: dict(c) for k, c in sorted(self.by_key.items())}

    def errors_dict(self) -> dict[str, int]:
        return dict(self.handler_errors)


def decode_strict(data: bytes | memoryview, expected: type[T] | None = None) -> T:
    """Decode or raise :class:`DecodeError` with a reason as its first argument."""
    try:
        obj = msgpack.unpackb(data, object_hook=_object_hook, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError("malformed", str(exc)) from exc
    if not isinstance(obj, dict) or "_t" not in obj or "_v" not in obj:
        raise DecodeError("malformed", "not a tagged message")
    if obj["_v"] != SCHEMA_VERSION:
        raise DecodeError("version", f"schema {obj['_v']!r}, expected {SCHEMA_VERSION}")
    cls = _REGISTRY.get(obj["_t"]) if isinstance(obj["_t"], str) else None
    if cls is None or (expected is not None and cls is not expected):
        raise DecodeError("type", f"unexpected type {obj['_t']!r}")
    try:
        fields = {name: obj[name] for name in cls._wire_fields if name in obj}  # type: ignore[attr-defined]
        msg = cls(**fields)
    except TypeError as exc:
        raise DecodeError("malformed", str(exc)) from exc
    _check_types(cls, msg)
    validate = getattr(msg, "validate", None)
    if validate is not None:
        try:
            validate()
        except DecodeError:
            raise
        except (TypeError, ValueError, KeyError, IndexError, AttributeError) as exc:
            raise DecodeError("malformed", f"{type(exc).__name__}: {exc}") from exc
    return msg


_BASIC = {
    "float": (float, int),
    "int": (int,),
    "str": (str,),
    "bool": (bool,),
    "bytes": (bytes,),
    "np.ndarray": (np.ndarray,),
    "list": (list,),
    "dict": (dict,),
}


def _type_checks(cls: type) -> tuple[tuple[str, str, tuple[type, ...], bool], ...]:
    """(field, basic type name, allowed types, may be None) of each checked field of ``cls``,
    read from its annotations once and kept on the class (a decode per message reads them)."""
    checks = cls.__dict__.get("_wire_checks")
    if checks is None:
        rows = []
        for f in dataclasses.fields(cls):
            ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
            base = ann.split("[", 1)[0].split(" | ")[0]
            allowed = _BASIC.get(base)
            if allowed is not None:
                rows.append((f.name, base, allowed, "None" in ann))
        checks = tuple(rows)
        cls._wire_checks = checks  # type: ignore[attr-defined]
    return checks


def _check_types(cls: type, msg: Any) -> None:
    """Reject fields whose wire value has the wrong basic type (a float sent as a string)."""
    for name, base, allowed, nullable in _type_checks(cls):
        value = getattr(msg, name)
        if value is None and nullable:
            continue
        if isinstance(value, bool) and base in ("float", "int"):
            raise DecodeError("malformed", f"{name}: bool where {base} expected")
        if not isinstance(value, allowed):
            raise DecodeError("malformed", f"{name}: {type(value).__name__} where {base} expected")


def decode(
    data: bytes | memoryview,
    expected: type[T] | None = None,
    drops: DropCounter | None = None,
    *,
    key: str | None = None,
) -> T | None:
    """Decode and validate a message, or count the reason in ``drops`` (under ``key``, the
    Zenoh key it came on, when given) and return ``None``."""
    try:
        return decode_strict(data, expected)
    except DecodeError as exc:
        if drops is not None:
            detail = str(exc.args[1]) if len(exc.args) > 1 else ""
            drops.add(str(exc.args[0]), key=key, detail=detail)
        return None
