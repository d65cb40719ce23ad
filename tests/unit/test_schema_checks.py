"""The array checks' cheaper paths give the verdicts of the plain numpy checks they replace:
the same good arrays pass, the same bad ones fail with the same reason, for every dtype kind,
size, bound and non-finite value, and for every message type's valid sample and mutants."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from tests.fuzzing import mutants, valid_samples
from usar_swarm.base import schema
from usar_swarm.base.codec import DecodeError, DropCounter, decode, encode


def reference_array(
    name: str,
    value: Any,
    *,
    kind: str,
    shape: Any,
    max_size: int = 2**24,
    finite: bool = True,
    lo: float | None = None,
    hi: float | None = None,
) -> np.ndarray:
    """``schema.array`` as it was: one numpy reduction per check."""
    if not isinstance(value, np.ndarray):
        raise schema.fail("value", f"{name}: {type(value).__name__} where an array is expected")
    if value.dtype.kind not in kind:
        raise schema.fail("dtype", f"{name}: dtype {value.dtype.str}, expected kind {kind!r}")
    if value.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(value.shape, shape, strict=True)
    ):
        raise schema.fail("shape", f"{name}: shape {list(value.shape)}, expected {list(shape)}")
    if value.size > max_size:
        raise schema.fail("size", f"{name}: {value.size} elements (at most {max_size})")
    if value.size:
        if finite and value.dtype.kind == "f" and not np.isfinite(value).all():
            raise schema.fail("nonfinite", f"{name}: NaN or infinity")
        if lo is not None and value.min() < lo:
            raise schema.fail("range", f"{name}: a value below {lo}")
        if hi is not None and value.max() > hi:
            raise schema.fail("range", f"{name}: a value above {hi}")
    return value


def verdict(check: Any, value: Any, **kw: Any) -> tuple[str, str]:
    """("ok", "") or (reason, detail) of ``check``."""
    try:
        check("a", value, **kw)
    except DecodeError as exc:
        return str(exc.args[0]), str(exc.args[1])
    return "ok", ""


def arrays() -> list[np.ndarray]:
    """Good and bad arrays around the bounds (-1, 1) of every float width and other kinds."""
    out = []
    specials = [0.0, 1.0, -1.0, 1.0000001, -1.0000001, 2.0, -0.0, 1e-300, np.nan, np.inf, -np.inf]
    for dtype, size in itertools.product(
        ["f2", "f4", "f8", np.longdouble, "i1", "i8", "u1", "?"], [1, 3, 16, 17, 400]
    ):
        base = np.linspace(-0.5, 0.5, size)
        out.append(base.astype(dtype))
        for special, at in itertools.product(specials, [0, size // 2, size - 1]):
            arr = base.copy()
            arr[at] = special
            with np.errstate(invalid="ignore", over="ignore"):
                out.append(arr.astype(dtype))
        both = base.copy()
        both[0], both[-1] = np.nan, 5.0  # a NaN and an out-of-range value in one array
        with np.errstate(invalid="ignore"):
            out.append(both.astype(dtype))
    out.append(np.zeros(0, dtype="f4"))
    out.append(np.full((4, 4), 0.25, dtype="f4"))  # 2-D, small
    out.append(np.full((40, 40), 0.25, dtype="f4"))
    bad_2d = np.full((4, 4), 0.25)
    bad_2d[3, 3] = np.inf
    out.append(bad_2d)
    return out


BOUNDS = [(None, None), (-1.0, None), (None, 1.0), (-1.0, 1.0), (0, 1)]


@pytest.mark.parametrize("finite", [True, False])
@pytest.mark.parametrize(("lo", "hi"), BOUNDS)
def test_array_checks_keep_their_verdicts(finite, lo, hi):
    seen = set()
    for value in arrays():
        kw = {"kind": "fiub", "shape": (None,) * value.ndim, "finite": finite, "lo": lo, "hi": hi}
        with np.errstate(invalid="ignore"):
            want = verdict(reference_array, value, **kw)
            got = verdict(schema.array, value, **kw)
        assert got == want, (value.dtype, value.shape, value.ravel()[:4])
        seen.add(want[0])
    assert "ok" in seen and (lo is None and hi is None or "range" in seen)
    assert ("nonfinite" in seen) == finite


def all_verdicts() -> list[dict[str, int]]:
    """The drop counts of every valid sample and every mutant of it."""
    out = []
    for msg in valid_samples().values():
        for _, bad in [("", msg), *mutants(msg)]:
            drops = DropCounter()
            decode(encode(bad), type(bad), drops)
            out.append(drops.as_dict())
    return out


def test_every_message_keeps_its_verdicts(monkeypatch):
    new = all_verdicts()
    monkeypatch.setattr(schema, "array", reference_array)
    old = all_verdicts()
    assert new == old
    assert {} in new and any("nonfinite" in d for d in new) and any("range" in d for d in new)
