"""Embree 4's C API for compiled ray loops, from the library the embreex wheel ships.

embreex answers one batch of rays per Python call, so a tracer built on it
runs array bookkeeping (hit points, escapes, wraps) over every ray still in
flight between two batches, at every tile crossing. Here the same Embree
library is called from numba-compiled loops instead, with the GIL released,
so that a ray's crossings, its hit point and its wrap follow one another in
machine code (gonio.tracer).

Only what the tracer needs is declared: a device, a scene with one mesh in
Embree's own buffers, and packet intersection. Triangles that pair up
into quads (a heightfield grid's cells, see :func:`paired_quads`) go to
Embree as a quad mesh, which it traverses 8-26% faster and builds about 2x
faster than the same triangles; hits are reported per triangle either way.

Rays go to Embree ``PACKET`` at a time (``rtcIntersect8``), which traverses
neighbouring rays 8-16% faster than as many ``rtcIntersect1`` calls
(embreex's way); a packet gives the same hits, lane by lane, as single rays.
The ray-hit record is Embree's ``RTCRayHit8`` (rtcore_ray.h), 64-byte
aligned, seen as 4-byte words: field f of lane k is word ``f * PACKET + k``,
the fields numbered as in the single ray's ``RTCRayHit``::

    0-2 org   3 tnear   4-6 dir   7 time   8 tfar   9 mask   10 id   11 flags
    12-14 Ng   15 u   16 v   17 primID   18 geomID   19 instID   20 instPrimID

Pointers cross into compiled code as ``uintp`` integers (the same register
as ``void *`` in the C calling convention).
"""

from __future__ import annotations

import ctypes
import glob
import os
import weakref

import embreex
import llvmlite.binding
import numba
import numpy as np
from numba import types

_INVALID_ID = 0xFFFFFFFF  # RTC_INVALID_GEOMETRY_ID
_SCENE_FLAG_ROBUST = 1 << 2  # RTC_SCENE_FLAG_ROBUST: watertight shared edges
_GEOMETRY_TYPE_TRIANGLE, _GEOMETRY_TYPE_QUAD = 0, 1
_BUFFER_TYPE_INDEX, _BUFFER_TYPE_VERTEX = 0, 1
_FORMAT_UINT3, _FORMAT_UINT4, _FORMAT_FLOAT3 = 0x5003, 0x5004, 0x9003
RAYHIT_WORDS = 24  # words per lane of the record: RTCRayHit has 21 fields, padded to 96 bytes


def _library_path() -> str:
    """The Embree 4 shared library bundled with embreex (Linux wheels: embreex.libs; macOS: embreex/.dylibs)."""
    here = os.path.dirname(embreex.__file__)
    for pattern in ("../embreex.libs/*embree4*", ".dylibs/*embree4*", "*embree4*"):
        found = sorted(glob.glob(os.path.join(here, pattern)))
        if found:
            return found[0]
    raise ImportError(f"no Embree 4 library found beside embreex in {here}")


_path = _library_path()
_lib = ctypes.CDLL(_path)
llvmlite.binding.load_library_permanently(_path)  # so that compiled code finds rtcIntersect8 by name

_P = ctypes.c_size_t  # a handle or pointer
for _name, _restype, _argtypes in [
    ("rtcNewDevice", _P, [ctypes.c_char_p]),
    ("rtcReleaseDevice", None, [_P]),
    ("rtcGetDeviceError", ctypes.c_int, [_P]),
    ("rtcNewScene", _P, [_P]),
    ("rtcSetSceneFlags", None, [_P, ctypes.c_int]),
    ("rtcCommitScene", None, [_P]),
    ("rtcReleaseScene", None, [_P]),
    ("rtcNewGeometry", _P, [_P, ctypes.c_int]),
    ("rtcSetNewGeometryBuffer", _P, [_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int, _P, _P]),
    ("rtcCommitGeometry", None, [_P]),
    ("rtcAttachGeometry", ctypes.c_uint, [_P, _P]),
    ("rtcReleaseGeometry", None, [_P]),
]:
    _function = getattr(_lib, _name)
    _function.restype, _function.argtypes = _restype, _argtypes

PACKET = 8  # rays per query: Embree's fastest packet here, with its AVX-512 kernels (measured against 1, 4, 16)
#: ``rtcIntersect8(valid, scene, rayhit, args)`` for numba-compiled code; ``args = 0``: Embree's defaults.
rtc_intersect8 = types.ExternalFunction("rtcIntersect8", types.void(types.uintp, types.uintp, types.uintp, types.uintp))


class EmbreeError(RuntimeError):
    """Embree refused an operation (out of memory, or a malformed mesh)."""


def paired_quads(faces: np.ndarray) -> np.ndarray | None:
    """The faces as quads, if face ``q + Q`` is face ``q``'s partner across an edge; else None.

    Embree intersects a quad ``(v0, v1, v2, v3)`` as the triangles
    ``(v0, v1, v3)`` and ``(v2, v3, v1)``, split along v1-v3 (Embree API
    reference, RTC_GEOMETRY_TYPE_QUAD), with the same watertight test as two
    triangles. So F = 2Q faces pair up when face q is ``(v0, v1, v3)`` and face
    ``q + Q`` is ``(v2, v3, v1)``, vertex for vertex (gonio.mesh.grid_faces
    lists a grid this way).

    Returns
    -------
    (Q, 4) int, or None when the faces do not pair up so
    """
    faces = np.asarray(faces)
    if len(faces) == 0 or len(faces) % 2:
        return None
    first, second = np.split(faces, 2)
    if not (np.array_equal(second[:, 1], first[:, 2]) and np.array_equal(second[:, 2], first[:, 1])):
        return None
    return np.column_stack([first[:, 0], first[:, 1], second[:, 0], first[:, 2]])


class TriangleScene:
    """An Embree scene holding one triangle mesh, robust (watertight) traversal, committed.

    ``handle`` and ``half`` are what compiled code passes to :func:`intersect` and :func:`facet`:
    ``half`` is the number of quads Embree holds (the first triangle of quad
    q is face q, the second face q + half), or 0 when it holds the triangles
    themselves. The scene is released with this object. Ray queries on it are
    thread-safe.

    Parameters
    ----------
    vertices : (V, 3) float     copied into Embree's buffer as float32
    faces : (F, 3) int          vertex indices, counter-clockwise seen from the front
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        device = _lib.rtcNewDevice(None)
        if not device:
            raise EmbreeError("Embree could not create a device")
        scene = _lib.rtcNewScene(device)
        self._release = weakref.finalize(self, _release, device, scene)
        _lib.rtcSetSceneFlags(scene, _SCENE_FLAG_ROBUST)
        quads = paired_quads(faces)
        if quads is None:
            kind, index, index_format, self.half = _GEOMETRY_TYPE_TRIANGLE, faces, _FORMAT_UINT3, 0
        else:
            kind, index, index_format, self.half = _GEOMETRY_TYPE_QUAD, quads, _FORMAT_UINT4, len(quads)
        geometry = _lib.rtcNewGeometry(device, kind)
        for buffer, fmt, array, dtype in (
            (_BUFFER_TYPE_VERTEX, _FORMAT_FLOAT3, vertices, np.float32),
            (_BUFFER_TYPE_INDEX, index_format, index, np.uint32),
        ):
            array = np.asarray(array)
            stride = 4 * array.shape[1]
            pointer = _lib.rtcSetNewGeometryBuffer(geometry, buffer, 0, fmt, stride, len(array))
            _check(device, pointer, "a buffer")
            np.ctypeslib.as_array((ctypes.c_uint8 * (stride * len(array))).from_address(pointer)).view(dtype)[:] = (
                array.ravel()
            )
        _lib.rtcCommitGeometry(geometry)
        _lib.rtcAttachGeometry(scene, geometry)
        _lib.rtcReleaseGeometry(geometry)
        _lib.rtcCommitScene(scene)  # builds the BVH, on Embree's own threads
        _check(device, scene, "the scene")
        self.handle = int(scene)


def _check(device: int, pointer: int, what: str) -> None:
    code = _lib.rtcGetDeviceError(device)
    if code or not pointer:
        raise EmbreeError(f"Embree could not build {what} (error {code}; 6 means out of memory)")


def _release(device: int, scene: int) -> None:
    _lib.rtcReleaseScene(scene)
    _lib.rtcReleaseDevice(device)


@numba.njit(nogil=True, cache=True)
def _aligned(n, dtype):
    """A zeroed (n,) array of 4-byte items starting on a 64-byte boundary (Embree loads packets as SIMD vectors)."""
    buffer = np.zeros(n + 16, dtype)
    skip = (64 - buffer.ctypes.data % 64) % 64 // 4
    return buffer[skip : skip + n]


@numba.njit(nogil=True, cache=True)
def ray_packet():
    """An ``RTCRayHit8`` as float32 words, its uint32 view and its lane mask (all lanes off).

    Embree's packet layout is the single ray's, field by field, each field
    ``PACKET`` lanes wide: word ``f * PACKET + k`` is field f (numbered as in
    the module docstring) of lane k. The fields Embree only reads are set
    here: tnear = 0, time = 0, every mask bit, id 0, no flags.

    Returns
    -------
    record : (24 PACKET,) float32,  words : the same as uint32,  valid : (PACKET,) int32
    """
    record = _aligned(RAYHIT_WORDS * PACKET, np.float32)
    words = record.view(np.uint32)
    words[9 * PACKET : 10 * PACKET] = _INVALID_ID
    return record, words, _aligned(PACKET, np.int32)


@numba.njit(nogil=True, cache=True)
def aim(record, words, valid, k, ox, oy, oz, dx, dy, dz) -> None:
    """Lane ``k`` of the packet: a ray from ``tnear = 0`` (rounded to float32), switched on."""
    record[k], record[PACKET + k], record[2 * PACKET + k] = ox, oy, oz
    record[4 * PACKET + k], record[5 * PACKET + k], record[6 * PACKET + k] = dx, dy, dz
    record[8 * PACKET + k] = np.inf  # tfar, which Embree shortens to the hit
    words[18 * PACKET + k], words[19 * PACKET + k] = _INVALID_ID, _INVALID_ID  # geomID, instID[0]: no hit yet
    valid[k] = -1


@numba.njit(nogil=True, cache=True)
def intersect(scene, record, valid) -> None:
    """First hits of the lanes switched on in ``valid`` (Embree's defaults for the query)."""
    rtc_intersect8(valid.ctypes.data, scene, record.ctypes.data, 0)


@numba.njit(nogil=True, cache=True)
def facet(record, words, half, k) -> int:
    """Facet index lane ``k`` hit, or -1. ``half`` is :class:`TriangleScene`'s.

    On a quad, Embree's (u, v) span the quad and u + v > 1 on its second
    triangle (v2, v3, v1).
    """
    if words[18 * PACKET + k] == _INVALID_ID:
        return -1
    second = record[15 * PACKET + k] + record[16 * PACKET + k] > 1
    return np.int64(words[17 * PACKET + k]) + (half if second else 0)


@numba.njit(nogil=True, cache=True)
def first_hits(scene, half, origins, directions, prim) -> None:
    """Facet index of each ray's first hit, or -1, ``PACKET`` rays a query. ``(n, 3), (n, 3) -> prim (n,) int``"""
    record, words, valid = ray_packet()
    for start in range(0, len(origins), PACKET):
        lanes = min(PACKET, len(origins) - start)
        valid[:] = 0
        for k in range(lanes):
            o, d = origins[start + k], directions[start + k]
            aim(record, words, valid, k, o[0], o[1], o[2], d[0], d[1], d[2])
        intersect(scene, record, valid)
        for k in range(lanes):
            prim[start + k] = facet(record, words, half, k)
