"""Embree 4's C API called straight from numba, on the ``libembree4`` that ``embreex`` ships.

``embreex``'s ``EmbreeScene.run`` costs a Python call, argument checks and result arrays per
query and a Cython copy per ray: in the lidar's small per-step batches that is a third of the
time. Here scenes are built through the C API (``rtcNewScene``, ``rtcNewGeometry``, ...) with
``ctypes``, and rays go to ``rtcIntersect1`` from numba loops that call its address directly, so
a whole query (and the moving links' queries of a cast) is one compiled loop. The library is
``embreex``'s own, so the build options, the scene flags (``ROBUST``) and the triangles (three
unshared vertices each) are those of ``embreex``'s scenes and the distances are the same.

The single-ray ``RTCRayHit`` of ``embree4/rtcore_ray.h`` (16-byte aligned), in 32-bit words:

    0 org_x   1 org_y   2 org_z   3 tnear   4 dir_x   5 dir_y   6 dir_z   7 time
    8 tfar    9 mask   10 id     11 flags  12 Ng_x   13 Ng_y   14 Ng_z   15 u
   16 v      17 primID 18 geomID 19 instID[0]  (20 instPrimID[0] if built with instance arrays)

80 bytes, or 96 with ``instPrimID``. Kernels give Embree a 128-byte record, and ``load()``
checks the layout on the library itself (a known ray on one triangle, every word outside the
record's known fields left as it was) before anything uses it: a library that is missing, of
another major version, or laid out otherwise makes ``load`` raise ``RTCoreUnavailable`` with
the reason, and the caster falls back to ``embreex``'s own queries.
"""

from __future__ import annotations

import ctypes
import sys
from functools import cache
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

# Enumerations of embree4/rtcore_*.h
RTC_DEVICE_PROPERTY_VERSION = 0
RTC_GEOMETRY_TYPE_TRIANGLE = 0
RTC_BUFFER_TYPE_INDEX = 0
RTC_BUFFER_TYPE_VERTEX = 1
RTC_FORMAT_UINT3 = 0x5003
RTC_FORMAT_FLOAT3 = 0x9003
RTC_SCENE_FLAG_NONE = 0
RTC_SCENE_FLAG_ROBUST = 1 << 2
BUILD_QUALITIES = {"low": 0, "medium": 1, "high": 2}  # RTCBuildQuality
RTC_INVALID_GEOMETRY_ID = 0xFFFFFFFF

# RTCRayHit word offsets (see the module docstring)
ORG, TNEAR, DIR, TIME, TFAR, MASK, ID, FLAGS = 0, 3, 4, 7, 8, 9, 10, 11
NG, U, V, PRIM_ID, GEOM_ID, INST_ID, INST_PRIM_ID = 12, 15, 16, 17, 18, 19, 20
RECORD_WORDS = 32  # 128 bytes: room for either hit layout
RECORD_ALIGN = 16

_SIGNATURES = {  # restype, argtypes of every entry point used
    "rtcNewDevice": (ctypes.c_void_p, [ctypes.c_char_p]),
    "rtcReleaseDevice": (None, [ctypes.c_void_p]),
    "rtcGetDeviceProperty": (ctypes.c_ssize_t, [ctypes.c_void_p, ctypes.c_int]),
    "rtcGetDeviceError": (ctypes.c_int, [ctypes.c_void_p]),
    "rtcNewScene": (ctypes.c_void_p, [ctypes.c_void_p]),
    "rtcSetSceneFlags": (None, [ctypes.c_void_p, ctypes.c_int]),
    "rtcSetSceneBuildQuality": (None, [ctypes.c_void_p, ctypes.c_int]),
    "rtcSetGeometryBuildQuality": (None, [ctypes.c_void_p, ctypes.c_int]),
    "rtcCommitScene": (None, [ctypes.c_void_p]),
    "rtcReleaseScene": (None, [ctypes.c_void_p]),
    "rtcNewGeometry": (ctypes.c_void_p, [ctypes.c_void_p, ctypes.c_int]),
    "rtcSetNewGeometryBuffer": (
        ctypes.c_void_p,
        [
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_uint,
            ctypes.c_int,
            ctypes.c_size_t,
            ctypes.c_size_t,
        ],
    ),  # fmt: skip
    "rtcCommitGeometry": (None, [ctypes.c_void_p]),
    "rtcAttachGeometry": (ctypes.c_uint, [ctypes.c_void_p, ctypes.c_void_p]),
    "rtcReleaseGeometry": (None, [ctypes.c_void_p]),
    "rtcIntersect1": (None, [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]),
    "rtcIntersect8": (None, [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]),
}
PACKET = 8  # rays per rtcIntersect8 call: RTCRayHit8 is the single record's words, 8 lanes each
PACKET_ALIGN = 32


class RTCoreUnavailable(RuntimeError):
    """The direct path cannot be used here; the message says why."""


# --------------------------------------------------------------------------- numba kernels


@intrinsic
def _intersect1(typingctx, fn, scene, record):
    """``rtcIntersect1(scene, record, NULL)`` through the function address ``fn``."""
    if not (isinstance(fn, types.Integer) and isinstance(scene, types.Integer)):
        return None
    if not (isinstance(record, types.Array) and record.layout == "C"):
        return None

    def codegen(context, builder, signature, args):
        fn_addr, scene_addr, rec = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p])
        target = builder.inttoptr(fn_addr, fnty.as_pointer())
        data = context.make_array(signature.args[2])(context, builder, rec).data
        builder.call(
            target,
            [builder.inttoptr(scene_addr, i8p), builder.bitcast(data, i8p), ir.Constant(i8p, None)],
        )
        return context.get_dummy_value()

    return types.void(fn, scene, record), codegen


@intrinsic
def _intersect8(typingctx, fn, valid, scene, record):
    """``rtcIntersect8(valid, scene, record, NULL)`` through the function address ``fn``."""
    if not (isinstance(fn, types.Integer) and isinstance(scene, types.Integer)):
        return None
    if not all(isinstance(a, types.Array) and a.layout == "C" for a in (valid, record)):
        return None

    def codegen(context, builder, signature, args):
        fn_addr, mask, scene_addr, rec = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p, i8p])
        target = builder.inttoptr(fn_addr, fnty.as_pointer())
        mask_data = context.make_array(signature.args[1])(context, builder, mask).data
        data = context.make_array(signature.args[3])(context, builder, rec).data
        builder.call(
            target,
            [
                builder.bitcast(mask_data, i8p),
                builder.inttoptr(scene_addr, i8p),
                builder.bitcast(data, i8p),
                ir.Constant(i8p, None),
            ],
        )
        return context.get_dummy_value()

    return types.void(fn, valid, scene, record), codegen


@intrinsic
def _address(typingctx, arr):
    """The address of an array's first element."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        return builder.ptrtoint(data, ir.IntType(64))

    return types.int64(arr), codegen


@numba.njit(cache=True)
def _aligned(words: int, align: int) -> np.ndarray:
    """``words`` zeroed uint32 words starting on an ``align``-byte boundary."""
    raw = np.zeros(words + align // 4, np.uint32)
    skip = ((-_address(raw)) % align) // 4
    return raw[skip : skip + words]


@numba.njit(cache=True)
def _record() -> np.ndarray:
    """A 16-byte aligned, zeroed RTCRayHit record of ``RECORD_WORDS`` uint32 words."""
    return _aligned(RECORD_WORDS, RECORD_ALIGN)


@numba.njit(cache=True, nogil=True)
def intersect8_distances(fn8, scene, o, d, tfar) -> None:
    """``intersect_distances`` eight rays per ``rtcIntersect8`` call (a lidar's neighbouring
    beams are coherent: about a tenth faster); the same hits, lane by lane."""
    n_words = RECORD_WORDS * PACKET
    rec = _aligned(n_words, PACKET_ALIGN)
    f = rec.view(np.float32)
    valid = _aligned(PACKET, PACKET_ALIGN).view(np.int32)
    for s in range(0, o.shape[0], PACKET):
        m = min(PACKET, o.shape[0] - s)
        for j in range(PACKET):
            if j >= m:
                valid[j] = 0
                continue
            i = s + j
            valid[j] = -1
            f[ORG * PACKET + j], f[(ORG + 1) * PACKET + j] = o[i, 0], o[i, 1]
            f[(ORG + 2) * PACKET + j], f[TNEAR * PACKET + j] = o[i, 2], 0.0
            f[DIR * PACKET + j], f[(DIR + 1) * PACKET + j] = d[i, 0], d[i, 1]
            f[(DIR + 2) * PACKET + j], f[TIME * PACKET + j] = d[i, 2], 0.0
            f[TFAR * PACKET + j] = tfar[i]
            rec[MASK * PACKET + j] = RTC_INVALID_GEOMETRY_ID
            rec[ID * PACKET + j], rec[FLAGS * PACKET + j] = 0, 0
            rec[PRIM_ID * PACKET + j] = RTC_INVALID_GEOMETRY_ID
            rec[GEOM_ID * PACKET + j] = RTC_INVALID_GEOMETRY_ID
            rec[INST_ID * PACKET + j] = RTC_INVALID_GEOMETRY_ID
        _intersect8(fn8, valid, scene, rec)
        for j in range(m):
            tfar[s + j] = f[TFAR * PACKET + j]


@numba.njit(cache=True, inline="always")
def _ray_tfar(fn, scene, rec, f, ox, oy, oz, dx, dy, dz, tfar) -> float:
    """One ray, ``tfar`` in: the hit distance if nearer, else ``tfar``."""
    # Ray in, hit invalid (RTCRayHit as rtcore_ray.h lays it out)
    f[ORG], f[ORG + 1], f[ORG + 2], f[TNEAR] = ox, oy, oz, 0.0
    f[DIR], f[DIR + 1], f[DIR + 2], f[TIME] = dx, dy, dz, 0.0
    f[TFAR] = tfar
    rec[MASK], rec[ID], rec[FLAGS] = RTC_INVALID_GEOMETRY_ID, 0, 0
    rec[PRIM_ID] = RTC_INVALID_GEOMETRY_ID
    rec[GEOM_ID] = RTC_INVALID_GEOMETRY_ID
    rec[INST_ID] = RTC_INVALID_GEOMETRY_ID
    _intersect1(fn, scene, rec)
    return f[TFAR]


@numba.njit(cache=True, nogil=True)
def intersect_distances(fn, scene, o, d, tfar) -> None:
    """Shorten ``tfar`` (N,) float32 in place to each ray's first hit in ``scene``; rays are
    float32 (N, 3) origins and directions, starting at distance 0. Runs without the GIL:
    queries on a committed scene are thread-safe, so threads can share a batch."""
    rec = _record()
    f = rec.view(np.float32)
    for i in range(o.shape[0]):
        tfar[i] = _ray_tfar(fn, scene, rec, f, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1],
                            d[i, 2], tfar[i])  # fmt: skip


@numba.njit(cache=True)
def intersect_groups(fn, scenes, offsets, rays, lo, ld, best) -> None:
    """Group ``j`` (rows ``offsets[j]:offsets[j + 1]`` of ``lo``/``ld``, float32 rays in the
    frame of ``scenes[j]``) against its scene: ``best[rays[k]]`` shortened in place."""
    rec = _record()
    f = rec.view(np.float32)
    for j in range(offsets.size - 1):
        scene = scenes[j]
        for k in range(offsets[j], offsets[j + 1]):
            i = rays[k]
            best[i] = _ray_tfar(fn, scene, rec, f, lo[k, 0], lo[k, 1], lo[k, 2], ld[k, 0],
                                ld[k, 1], ld[k, 2], best[i])  # fmt: skip


# --------------------------------------------------------------------------- the library


def library_candidates() -> list[Path]:
    """Where ``embreex`` keeps its ``libembree4``: beside the package in ``embreex.libs``
    (auditwheel, Linux), in ``embreex/.dylibs`` (delocate, macOS), or in the package."""
    import embreex

    pkg = Path(embreex.__file__).resolve().parent
    names = ("libembree4*.so*", "libembree4*.dylib", "embree4*.dll")
    found: list[Path] = []
    for folder in (pkg.parent / "embreex.libs", pkg / ".dylibs", pkg):
        for pattern in names:
            found += sorted(p for p in folder.glob(pattern) if p not in found)
    return found


class RTCore:
    """The C entry points of one ``libembree4`` and one device on it (scene builds may use
    Embree's threads; every query runs on the calling thread)."""

    def __init__(self, path: Path) -> None:
        # embreex's extension first: its loader already resolved the library and its TBB
        import embreex.rtcore  # noqa: F401

        try:
            self.lib = ctypes.CDLL(str(path))
        except OSError as err:
            raise RTCoreUnavailable(f"cannot load {path}: {err}") from None
        for name, (restype, argtypes) in _SIGNATURES.items():
            try:
                fn = getattr(self.lib, name)
            except AttributeError:
                raise RTCoreUnavailable(f"{path.name} has no {name}") from None
            fn.restype, fn.argtypes = restype, argtypes
        self.path = path
        self.device = self.lib.rtcNewDevice(None)
        if not self.device:
            raise RTCoreUnavailable(
                f"rtcNewDevice failed (error {self.lib.rtcGetDeviceError(None)})"
            )
        self.version = int(self.lib.rtcGetDeviceProperty(self.device, RTC_DEVICE_PROPERTY_VERSION))
        if self.version // 10000 != 4:
            raise RTCoreUnavailable(f"{path.name} is Embree {self.version}, not 4.x")
        self.intersect1 = ctypes.cast(self.lib.rtcIntersect1, ctypes.c_void_p).value or 0
        self.intersect8 = ctypes.cast(self.lib.rtcIntersect8, ctypes.c_void_p).value or 0

    def __del__(self) -> None:
        if getattr(self, "device", None):
            self.lib.rtcReleaseDevice(self.device)

    def new_scene(
        self, triangles: np.ndarray, *, robust: bool = True, quality: str = "medium"
    ) -> Scene:
        """A committed scene of (T, 3, 3) triangles, three unshared vertices each, as
        ``embreex``'s ``TriangleMesh`` builds them; ``robust`` sets ``RTC_SCENE_FLAG_ROBUST``
        and ``quality`` is the BVH's ``RTCBuildQuality`` (embreex's: robust, medium)."""
        tris = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3, 3)
        lib, n, q = self.lib, len(tris), BUILD_QUALITIES[quality]
        scene = lib.rtcNewScene(self.device)
        lib.rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST if robust else RTC_SCENE_FLAG_NONE)
        lib.rtcSetSceneBuildQuality(scene, q)
        if n:
            geom = lib.rtcNewGeometry(self.device, RTC_GEOMETRY_TYPE_TRIANGLE)
            lib.rtcSetGeometryBuildQuality(geom, q)
            # Embree pads the buffers it allocates itself for its 16-byte vertex loads
            vb = lib.rtcSetNewGeometryBuffer(
                geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, 3 * n
            )
            ib = lib.rtcSetNewGeometryBuffer(
                geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, n
            )
            if not (vb and ib):
                raise RTCoreUnavailable(f"rtcSetNewGeometryBuffer failed for {n} triangles")
            index = np.arange(3 * n, dtype=np.uint32)  # named: a temporary's memory is freed
            ctypes.memmove(vb, tris.ctypes.data, tris.nbytes)
            ctypes.memmove(ib, index.ctypes.data, index.nbytes)
            lib.rtcCommitGeometry(geom)
            lib.rtcAttachGeometry(scene, geom)
            lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(scene)
        if err := lib.rtcGetDeviceError(self.device):
            lib.rtcReleaseScene(scene)
            raise RuntimeError(f"embree error {err} building a scene of {n} triangles")
        return Scene(self, scene, n)

    def check_layout(self) -> None:
        """Cast a known ray at one triangle through ``ctypes`` into a record of sentinels:
        the distance, ids and barycentrics must land where the layout says, and no word
        past the hit's known fields may change (Embree writes no more than the record)."""
        tri = np.array([[[1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [1.0, 0.0, 1.0]]])
        scene = self.new_scene(tri)
        rec = np.full(RECORD_WORDS, 0xDEADBEEF, np.uint32)
        f = rec.view(np.float32)
        f[ORG : ORG + 3] = 0.0  # from the origin along +x, 1 m to the triangle
        f[DIR : DIR + 3] = 1.0, 0.0, 0.0
        f[TNEAR], f[TIME], f[TFAR] = 0.0, 0.0, 5.0
        rec[MASK], rec[ID], rec[FLAGS] = RTC_INVALID_GEOMETRY_ID, 7, 0
        rec[PRIM_ID] = rec[GEOM_ID] = rec[INST_ID] = RTC_INVALID_GEOMETRY_ID
        before = rec.copy()
        self.lib.rtcIntersect1(scene.handle, rec.ctypes.data, None)
        hit = (
            abs(f[TFAR] - 1.0) < 1e-6
            and rec[GEOM_ID] == 0
            and rec[PRIM_ID] == 0
            and 0.0 <= f[U] <= 1.0
            and 0.0 <= f[V] <= 1.0
            and abs(abs(f[NG]) - np.abs(f[NG : NG + 3]).max()) < 1e-6  # a +-x normal
        )
        untouched = np.array_equal(rec[INST_PRIM_ID + 1 :], before[INST_PRIM_ID + 1 :])
        if not (hit and untouched and np.array_equal(rec[:TFAR], before[:TFAR])):
            raise RTCoreUnavailable(
                f"RTCRayHit layout of {self.path.name} is not embree 4's: record {rec.tolist()}"
            )
        self._check_packets(scene)

    def _check_packets(self, scene: Scene) -> None:
        """Eleven rays (a full packet and a partial one) at the check's triangle, hitting and
        missing, through ``rtcIntersect8`` and ``rtcIntersect1``: packets are used only if
        every distance is the same (a library built without ray packets gives other ones)."""
        k = np.arange(11)
        o = np.zeros((11, 3), np.float32)
        d = np.stack([np.ones(11), 0.25 * (k - 5), 0.1 * (k % 3)], axis=1).astype(np.float32)
        one = np.full(11, 5.0, np.float32)
        eight = one.copy()
        intersect_distances(self.intersect1, scene.handle, o, d, one)
        intersect8_distances(self.intersect8, scene.handle, o, d, eight)
        if not (np.array_equal(one, eight) and (one < 5.0).sum() >= 3 and (one == 5.0).any()):
            self.intersect8 = 0


class Scene:
    """A committed Embree scene; released with its last reference."""

    def __init__(self, core: RTCore, handle: int, triangles: int) -> None:
        self.core, self.handle, self.triangles = core, handle, triangles

    def __del__(self) -> None:
        if getattr(self, "handle", None):
            self.core.lib.rtcReleaseScene(self.handle)
            self.handle = 0


@cache
def load() -> RTCore:
    """The library ``embreex`` ships, checked (version, entry points, ray layout); raises
    ``RTCoreUnavailable`` with the reason otherwise. Loaded once per process."""
    try:
        candidates = library_candidates()
    except ImportError as err:
        raise RTCoreUnavailable(f"embreex is not installed: {err}") from None
    if not candidates:
        raise RTCoreUnavailable(f"no libembree4 found beside embreex ({sys.platform})")
    core = RTCore(candidates[0])
    core.check_layout()
    return core
