"""pymunk Spaces stepped, and their bodies read and written, from compiled code: what the batched
physics worlds (:mod:`physics.batched`) call once per control period for many small Spaces,
where pymunk's own Python around each call (``Space.step``: ~2 us, for objects callbacks add
or remove during the step, which the batched worlds' callbacks never do; ``pymunk.batch``'s
get and set: one call, buffer and data block per Space) would cost more than the step.

It holds chipmunk's ``cpSpaceStep`` and ``cpSpaceEachBody`` as ctypes function pointers, which
numba calls directly; the body iterators are those pymunk.batch passes to ``cpSpaceEachBody``
(``pmSpaceBody{Get,Set}IteratorFuncBatched``), with its ``pmBatchedData`` blocks and Buffers.
The contact callbacks still run, in Python, as from pymunk's own step.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pymunk.batch as pb
from numba import njit
from pymunk._chipmunk_cffi import ffi, lib

_CP_SPACE_STEP = ctypes.CFUNCTYPE(None, ctypes.c_size_t, ctypes.c_double)(
    int(ffi.cast("uintptr_t", ffi.addressof(lib, "cpSpaceStep"))))
_CP_SPACE_EACH_BODY = ctypes.CFUNCTYPE(None, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t)(
    int(ffi.cast("uintptr_t", ffi.addressof(lib, "cpSpaceEachBody"))))
"""chipmunk's ``cpSpaceStep(space, dt)`` and ``cpSpaceEachBody(space, func, data)``, callable
from compiled code (the pointers as addresses)."""
READ = pb.BodyFields.BODY_ID | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
"""What a read takes of every body (the id tells whose record it is)."""
WRITE = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
"""What a write sets of every body."""


@njit  # not cached: it holds the address of cpSpaceStep in this process
def step_spaces(addr, key, h, n):
    """``n`` steps of ``h`` of each Space ``addr[k]``, k in ``key``: ``cpSpaceStep`` called from
    compiled code (the contact callbacks still run, in Python, as from pymunk's own step)."""
    for _ in range(n):
        for k in key:
            _CP_SPACE_STEP(addr[k], h)


@njit  # not cached, as step_spaces
def each_body(addr, key, func, data):
    """``cpSpaceEachBody(addr[k], func, data)`` for each k in ``key``."""
    for k in key:
        _CP_SPACE_EACH_BODY(addr[k], func, data)


class BodyIO:
    """Every body of many Spaces read, or written, in one buffer: pymunk.batch's body iterators
    (those of ``get_space_bodies`` and ``set_space_bodies``) run Space after Space, from compiled
    code (:func:`each_body`). A read gives (ids, float records), views of its buffer valid until
    the next read (``cols``: where position, velocity and angular velocity lie in a record; the
    buffer is pymunk's, grown by its iterator); a write takes (M, 3) velocity and angular
    velocity records in the order of the last read of the same Spaces (its buffer is this
    side's, of ``capacity`` records, which the setter only reads: the two are never one)."""

    def __init__(self, capacity: int):
        self._rbuf = pb.Buffer()
        self._get = ffi.new("pmBatchedData *")
        self._get.fields = READ.value
        self._get.floatArray = self._rbuf._float_arr
        self._get.intArray = self._rbuf._int_arr
        self._records = np.zeros((capacity, pb.get_body_layout(WRITE).float_stride))
        self._wbuf = pb.Buffer()
        self._wbuf.set_float_buf(self._records.reshape(-1))
        self._set = ffi.new("pmBatchedData *")
        self._set.fields = WRITE.value
        self._set.floatArray = self._wbuf._float_arr
        self._set.intArray = self._wbuf._int_arr
        address = lambda c: int(ffi.cast("uintptr_t", c))  # noqa: E731
        self._get_call = (address(ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")), address(self._get))
        self._set_call = (address(ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")), address(self._set))
        layout = pb.get_body_layout(READ)
        self.cols = np.array([layout[f][0] for f in (pb.BodyFields.POSITION, pb.BodyFields.VELOCITY,
                                                     pb.BodyFields.ANGULAR_VELOCITY)])
        self._stride = layout.float_stride

    def read(self, addr: np.ndarray, key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bodies of Spaces ``addr[key]``."""
        self._rbuf.clear()
        each_body(addr, key, *self._get_call)
        ids = np.frombuffer(self._rbuf.int_buf(), dtype=np.uintp)
        f = np.frombuffer(self._rbuf.float_buf(), dtype=np.float64).reshape(-1, self._stride)
        return ids, f

    def records(self, m: int) -> np.ndarray:
        """The write buffer's first ``m`` records, to fill before :meth:`write`."""
        return self._records[:m]

    def write(self, addr: np.ndarray, key: np.ndarray) -> None:
        """Set the bodies of Spaces ``addr[key]`` from the records filled."""
        self._set.floatArray.num = 0  # the setter's cursor, as set_space_bodies does
        each_body(addr, key, *self._set_call)
