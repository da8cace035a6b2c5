"""Compiled kernels: numba's ``njit`` when it can be had, the same Python code when not.

Every kernel is written once, as plain Python over numpy arrays, and decorated with
:func:`njit`. With numba installed (a declared dependency) it is compiled to machine code on
first use and cached on disk, so a machine compiles it once; without numba, or with
``SNAKE_MJ_NO_JIT=1`` in the environment, the very same function runs as Python (slowly),
and :func:`status` says so (the CLI and the benchmarks report it). There is no second
implementation to keep in step.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

_DISABLED = os.environ.get("SNAKE_MJ_NO_JIT", "").strip() not in ("", "0")
try:  # pragma: no cover - which branch runs depends on the machine
    if _DISABLED:
        raise ImportError("SNAKE_MJ_NO_JIT is set")
    import numba as _numba
    _REASON = None
except Exception as exc:  # noqa: BLE001 - any failure to get numba means: run as Python
    _numba = None
    _REASON = f"{type(exc).__name__}: {exc}"

_compile_s: dict[str, float] = {}


def enabled() -> bool:
    """True when kernels are compiled by numba."""
    return _numba is not None


def status() -> str:
    """One line: compiled (numba version) or interpreted, and why."""
    if _numba is not None:
        return f"compiled kernels (numba {_numba.__version__})"
    return f"interpreted kernels (no numba: {_REASON}); runs are much slower"


def njit(fn: Callable | None = None, **options: Any):
    """``numba.njit(cache=True, **options)`` when numba is available, else ``fn`` itself."""
    def wrap(f: Callable) -> Callable:
        if _numba is None:
            return f
        return _numba.njit(cache=True, **options)(f)
    return wrap(fn) if fn is not None else wrap


def warm(name: str, fn: Callable[[], Any]) -> float:
    """Run ``fn`` (a call that triggers compilation or a cache load) once per process and
    record how long it took [s] under ``name`` (:func:`compile_times`)."""
    if name in _compile_s:
        return 0.0
    t0 = time.perf_counter()
    fn()
    _compile_s[name] = time.perf_counter() - t0
    if _numba is None:
        log.debug("%s: %s", name, status())
    return _compile_s[name]


def compile_times() -> dict[str, float]:
    """Seconds each :func:`warm` call took in this process (compilation or cache load)."""
    return dict(_compile_s)


if _numba is None and not _DISABLED:  # pragma: no cover
    log.warning("%s", status())
