"""Flush subnormal floats to zero (x86-64 MXCSR FTZ + DAZ) for the calling thread, through glibc's fenv.

Training at small trial length scales makes the kernel matrix nearly diagonal; the inverse that the
NLL gradient needs (LAPACK dpotri) then fills with products of tiny numbers that go subnormal, and
subnormal arithmetic is about 100 times slower on x86: one evaluation took 263 ms instead of 47 ms.
Values below 2.2e-308 do not change the likelihood, so training runs with them flushed to zero.
A no-op where it does not apply (not x86-64 Linux with glibc).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform
from contextlib import contextmanager

_FTZ_DAZ = 0x8040  # MXCSR bits 15 (flush to zero) and 6 (denormals are zero)


class _FEnv(ctypes.Structure):
    """glibc's fenv_t on x86-64: the x87 environment (28 bytes), then MXCSR."""

    _fields_ = [("x87", ctypes.c_ubyte * 28), ("mxcsr", ctypes.c_uint)]


def _libm():
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return None
    name = ctypes.util.find_library("m")
    try:
        return ctypes.CDLL(name) if name else None
    except OSError:
        return None


_LIBM = _libm()


def set_flush_to_zero() -> _FEnv | None:
    """Turn FTZ + DAZ on for this thread; returns the previous environment (None if unsupported)."""
    if _LIBM is None:
        return None
    old = _FEnv()
    if _LIBM.fegetenv(ctypes.byref(old)) != 0:
        return None
    new = _FEnv.from_buffer_copy(old)
    new.mxcsr |= _FTZ_DAZ
    return old if _LIBM.fesetenv(ctypes.byref(new)) == 0 else None


def flush_to_zero_active() -> bool:
    if _LIBM is None:
        return False
    env = _FEnv()
    return _LIBM.fegetenv(ctypes.byref(env)) == 0 and (env.mxcsr & _FTZ_DAZ) == _FTZ_DAZ


@contextmanager
def flush_to_zero():
    """FTZ + DAZ inside the block, the previous floating-point environment restored after it."""
    old = set_flush_to_zero()
    try:
        yield
    finally:
        if old is not None:
            _LIBM.fesetenv(ctypes.byref(old))
