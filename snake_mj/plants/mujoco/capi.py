"""MuJoCo's C functions for the compiled plant loop, called by address.

The wheel's ``libmujoco`` (the library the Python bindings use) is opened with ctypes and
the addresses of the few functions the loop calls are kept in :data:`FN`; :func:`call2` /
:func:`call4` call such an address with pointer arguments (``MjModel._address``,
``MjData._address``, ``array.ctypes.data``). Compiled, they are a numba intrinsic, so the
address is a run-time value and the loop that calls them can be cached on disk (numba
refuses to cache code holding a ctypes function); interpreted (no numba), a ctypes call.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np

from snake_mj.core import compiled

NAMES = ("mj_fwdPosition", "mj_sensorPos", "mj_fwdVelocity", "mj_sensorVel", "mj_step2",
         "mj_mulM")
FWD_POSITION, SENSOR_POS, FWD_VELOCITY, SENSOR_VEL, STEP2, MUL_M = range(len(NAMES))


def _library() -> ctypes.CDLL:
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) +
                   glob.glob(os.path.join(here, "libmujoco*.dylib")) +
                   glob.glob(os.path.join(here, "mujoco.dll")))
    if not found:
        raise ImportError(f"no MuJoCo shared library next to the bindings in {here}")
    return ctypes.CDLL(found[0])


_LIB = _library()
FN = np.array([ctypes.cast(getattr(_LIB, name), ctypes.c_void_p).value for name in NAMES],
              dtype=np.int64)
"""Addresses of :data:`NAMES`, indexed by the constants above."""

if compiled.enabled():
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    def _caller(n_args: int):
        def typer(typingctx, fn, *args):
            if len(args) != n_args:
                return None

            def codegen(context, builder, signature, llargs):
                vp = ir.IntType(8).as_pointer()
                fnty = ir.FunctionType(ir.VoidType(), [vp] * n_args)
                f = builder.inttoptr(llargs[0], fnty.as_pointer())
                builder.call(f, [builder.inttoptr(a, vp) for a in llargs[1:]])
                return context.get_dummy_value()
            return types.void(fn, *args), codegen
        return typer

    @intrinsic
    def _call2(typingctx, fn, a, b):
        return _caller(2)(typingctx, fn, a, b)

    @intrinsic
    def _call4(typingctx, fn, a, b, c, e):
        return _caller(4)(typingctx, fn, a, b, c, e)

    @compiled.njit
    def call2(fn, a, b):
        """``fn(a, b)``: a C ``void f(void*, void*)`` at address ``fn`` (integers)."""
        _call2(fn, a, b)

    @compiled.njit
    def call4(fn, a, b, c, e):
        """``fn(a, b, c, e)``: a C ``void f(void*, void*, void*, void*)`` at address ``fn``."""
        _call4(fn, a, b, c, e)
else:  # pragma: no cover - interpreted kernels
    _protos = {2: ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 2),
               4: ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 4)}
    _made: dict[int, object] = {}

    def _fn(address: int, n_args: int):
        f = _made.get(address)
        if f is None:
            f = _made[address] = _protos[n_args](int(address))
        return f

    def call2(fn, a, b):
        _fn(fn, 2)(int(a), int(b))

    def call4(fn, a, b, c, e):
        _fn(fn, 4)(int(a), int(b), int(c), int(e))


# -- arrays by address ----------------------------------------------------------------------------
#
# A control period's kernel takes one (n, 4) int64 table of (address, shape...) rows instead of
# some fifty array arguments (numba unboxes every argument on every call: ~0.1 us each). The
# arrays behind the rows (mjData's own and the plant's buffers) must outlive the table.


def warning_stats(data: mujoco.MjData) -> np.ndarray:
    """(mjNWARNING, 2) int32 view of ``data.warning``: (lastinfo, number) per warning."""
    info, number = data.warning.lastinfo, data.warning.number
    n = len(number)
    if number.ctypes.data != info.ctypes.data + 4 or number.strides != (8,):
        raise ImportError("unexpected mjWarningStat layout in these MuJoCo bindings")
    block = (ctypes.c_int32 * (2 * n)).from_address(info.ctypes.data)
    return np.ctypeslib.as_array(block).reshape(n, 2)


def table(arrays: list[np.ndarray]) -> np.ndarray:
    """The address table of ``arrays`` (C-contiguous, float64 / int64 / int32, up to 3-D);
    integers (addresses) are rows of their own."""
    out = np.zeros((len(arrays), 4), dtype=np.int64)
    for i, a in enumerate(arrays):
        if isinstance(a, (int, np.integer)):
            out[i, 0] = a
            continue
        if not (isinstance(a, np.ndarray) and a.flags.c_contiguous and a.flags.writeable
                and a.dtype in (np.float64, np.int64, np.int32) and a.ndim <= 3):
            raise ValueError(f"row {i}: not a writeable C-contiguous float64/int64/int32 array")
        out[i, 0] = a.ctypes.data
        out[i, 1:1 + a.ndim] = a.shape
    return out


if compiled.enabled():
    from numba import carray

    def _pointer_to(dtype):
        @intrinsic
        def cast(typingctx, address):
            ptr = types.CPointer(dtype)

            def codegen(context, builder, signature, llargs):
                return builder.inttoptr(llargs[0], context.get_value_type(ptr))
            return ptr(address), codegen
        return cast

    _f64, _i64, _i32 = (_pointer_to(t) for t in (types.float64, types.int64, types.int32))

    # each takes one row of the table (a row, not an index: numba would compile one copy
    # per constant index)
    @compiled.njit
    def f64_1d(row):
        return carray(_f64(row[0]), (row[1],))

    @compiled.njit
    def f64_2d(row):
        return carray(_f64(row[0]), (row[1], row[2]))

    @compiled.njit
    def i64_1d(row):
        return carray(_i64(row[0]), (row[1],))

    @compiled.njit
    def i64_3d(row):
        return carray(_i64(row[0]), (row[1], row[2], row[3]))

    @compiled.njit
    def i32_2d(row):
        return carray(_i32(row[0]), (row[1], row[2]))
else:  # pragma: no cover - interpreted kernels
    def _view(ctype, row, ndim):
        shape = tuple(int(s) for s in row[1:1 + ndim])
        n = int(np.prod(shape))
        if n == 0:
            return np.zeros(shape, dtype=ctype)
        return np.ctypeslib.as_array((ctype * n).from_address(int(row[0]))).reshape(shape)

    def f64_1d(row):
        return _view(ctypes.c_double, row, 1)

    def f64_2d(row):
        return _view(ctypes.c_double, row, 2)

    def i64_1d(row):
        return _view(ctypes.c_int64, row, 1)

    def i64_3d(row):
        return _view(ctypes.c_int64, row, 3)

    def i32_2d(row):
        return _view(ctypes.c_int32, row, 2)
