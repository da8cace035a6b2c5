"""Compiled kernels: numba's ``njit`` when it can be had, the same Python code when not.

Every kernel is written once, as plain Python over numpy arrays, and decorated with
:func:`njit`. With numba installed (a declared dependency) it is compiled to machine code on
first use and cached on disk, so a machine compiles it once; without numba, or with
``SNAKE_MJ_NO_JIT=1`` in the environment, the very same function runs as Python (slowly),
and :func:`status` says so (the CLI and the benchmarks report it). There is no second
implementation to keep in step.

numba's own cache checks only the file that defines a kernel, so a kernel calling an edited
kernel of another module would keep running the old one. Kernels of this package are
therefore cached under a stamp of every snake_mj module that defines kernels: any edit to
one of them recompiles them all (:func:`_install_locators`).

How long this process spent compiling is measured in numba's compiler itself (its
``numba:compile`` events, :func:`compile_seconds`): a kernel loaded from the cache is never
counted, however long the load takes on a busy machine (:func:`compile_times` is the wall
time of each warm-up, compilation or cache load).
"""

from __future__ import annotations

import hashlib
import logging
import os
import threading
import time
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

_compile_s: dict[str, float] = {}
_compiled_in: dict[str, float] = {}
_PACKAGE = Path(__file__).resolve().parents[1]
_CACHE = False
"""Whether kernels are cached on disk (only with the package-wide stamp installed)."""


@lru_cache(maxsize=None)
def package_stamp() -> bytes:
    """SHA-256 of every module of snake_mj that defines kernels (names and contents)."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if b"njit" in text:
            digest.update(path.relative_to(_PACKAGE).as_posix().encode() + b"\0" + text)
    return digest.digest()


def _install_locators(caching) -> bool:
    """Put cache locators for this package's files, stamped with :func:`package_stamp`, in
    front of numba's own (user-provided dir, in-tree ``__pycache__``, user-wide dir)."""
    class _PackageStamp:
        def get_source_stamp(self):
            return package_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(_PACKAGE)
            except (ValueError, OSError):
                return None
            return super().from_function(py_func, py_file)

    bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
             caching.UserWideCacheLocator)
    ours = [type(f"SnakeMJ{b.__name__}", (_PackageStamp, b), {}) for b in bases]
    caching.CacheImpl._locator_classes[:0] = ours
    return True


_DISABLED = os.environ.get("SNAKE_MJ_NO_JIT", "").strip() not in ("", "0")
try:  # pragma: no cover - which branch runs depends on the machine
    if _DISABLED:
        raise ImportError("SNAKE_MJ_NO_JIT is set")
    import numba as _numba
    _REASON = None
    try:
        from numba.core import caching as _caching
        _CACHE = _install_locators(_caching)
    except Exception as exc:  # noqa: BLE001 - numba's private API moved: compile, do not cache
        log.info("numba kernels are not cached (%s: %s)", type(exc).__name__, exc)
except Exception as exc:  # noqa: BLE001 - any failure to get numba means: run as Python
    _numba = None
    _REASON = f"{type(exc).__name__}: {exc}"


class _CompileClock:
    """Seconds spent in numba's compiler (outermost ``numba:compile`` events: a kernel's
    compilation includes its callees') and every kernel compiled (callees too), in this
    process."""

    def __init__(self):
        self.depth, self.t0, self.seconds, self.kernels = 0, 0.0, 0.0, []

    def on_start(self, event) -> None:
        if self.depth == 0:
            self.t0 = time.perf_counter()
        self.depth += 1
        fn = getattr((event.data or {}).get("dispatcher"), "py_func", None)
        self.kernels.append(f"{fn.__module__}.{fn.__qualname__}" if fn is not None else "?")

    def on_end(self, event) -> None:
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.t0


def _compile_clock() -> _CompileClock:
    """A :class:`_CompileClock` listening to numba's compile events (one that never hears
    any without numba, or when numba's event API moved)."""
    if _numba is None:
        return _CompileClock()
    try:
        from numba.core import event
        clock = type("SnakeMJCompileClock", (_CompileClock, event.Listener), {})()
        event.register("numba:compile", clock)
        return clock
    except Exception as exc:  # noqa: BLE001 - numba's private API moved: count nothing
        log.info("numba compile events are not available (%s: %s)", type(exc).__name__, exc)
        return _CompileClock()


_CLOCK = _compile_clock()


def enabled() -> bool:
    """True when kernels are compiled by numba."""
    return _numba is not None


def status() -> str:
    """One line: compiled (numba version) or interpreted, and why."""
    if _numba is not None:
        return f"compiled kernels (numba {_numba.__version__})"
    return f"interpreted kernels (no numba: {_REASON}); runs are much slower"


def njit(fn: Callable | None = None, **options: Any):
    """``numba.njit(cache=True, **options)`` when numba is available (cached under the package
    stamp; not cached when that cannot be installed), else ``fn`` itself."""
    def wrap(f: Callable) -> Callable:
        if _numba is None:
            return f
        dispatcher = _numba.njit(cache=_CACHE, **options)(f)
        _KERNELS.append(dispatcher)
        return dispatcher
    return wrap(fn) if fn is not None else wrap


_KERNELS: list = []
"""Every dispatcher :func:`njit` made in this process (:func:`kernels`)."""


def kernels() -> list[tuple[str, int, int, int]]:
    """Every kernel of this process that has machine code now, as (``module.name``, signatures,
    signatures loaded from the cache, signatures compiled): a kernel called only from other
    kernels is part of their code, so it is listed only where this process compiled it."""
    out = []
    for d in _KERNELS:
        if d.overloads:
            st = d.stats
            out.append((f"{d.py_func.__module__}.{d.py_func.__qualname__}", len(d.overloads),
                        sum(st.cache_hits.values()), sum(st.cache_misses.values())))
    return out


def cache_dir() -> str | None:
    """Where this process's kernels are cached: numba's in-tree ``__pycache__`` folders of the
    package (``<package>/*/__pycache__``), or the one directory they share (NUMBA_CACHE_DIR);
    None when they are not cached."""
    paths = {Path(p) for d in _KERNELS
             if (p := getattr(getattr(d, "stats", None), "cache_path", None))}
    if not paths:
        return None
    if all(p.name == "__pycache__" and _PACKAGE in p.parents for p in paths):
        return f"{_PACKAGE}/*/__pycache__"
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and all(Path(user) in p.parents for p in paths):
        return user
    return ", ".join(sorted(map(str, paths)))


def params(name: str, fields) -> type:
    """A parameter set: a NamedTuple class of float fields ``fields`` (names, in order), the one
    declaration of what a kernel reads by name.

    Python builds it by keyword (a missing or unknown name raises), :func:`pack` makes it the
    float64 vector that crosses into the compiled code (one array: the cheapest argument), and
    the kernel turns that vector back into the same NamedTuple with :func:`unpack`, so it reads
    ``p.k_theta``; a name that is not declared does not compile. The order lives only here."""
    import sys
    from typing import NamedTuple
    cls = NamedTuple(name, [(f, float) for f in fields])
    cls.__module__ = sys._getframe(1).f_globals["__name__"]
    return cls


def indices(name: str, names) -> Any:
    """The positions of ``names`` (rows of an array a kernel indexes) as an IntEnum:
    ``indices("Rows", ("lambda", "pt_ref")).pt_ref == 1``. A kernel reads a member as a
    constant (``x[X.pt_ref, r]`` compiles to ``x[1, r]``; an IntEnum costs the compiler about
    2 ms a use, a NamedTuple constant 15), so the list of names is the only declaration of the
    order. A name that is a Python keyword gets a trailing ``_`` (``X.lambda_``)."""
    import enum
    import keyword
    import sys
    fields = [f"{n}_" if keyword.iskeyword(n) else n for n in names]
    return enum.IntEnum(name, fields, start=0, module=sys._getframe(1).f_globals["__name__"])


def pack(p) -> Any:
    """The float64 vector of the parameter set ``p`` (:func:`params`), in its field order."""
    import numpy as np
    return np.array(p, dtype=np.float64)


def _unpack_python(cls, vector):
    if len(vector) != len(cls._fields):
        raise ValueError(f"{cls.__name__}: {len(vector)} values for {len(cls._fields)} fields")
    return cls._make(vector)


def _unpack_intrinsic():
    """``unpack(cls, vector)`` for compiled kernels: one load per field into the NamedTuple (no
    copy loop; numba's ``to_fixed_tuple`` would cost about 1 µs a call at 36 fields)."""
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def unpack(typingctx, cls, vector):
        if not isinstance(cls, types.NamedTupleClass):
            return None
        n = len(cls.instance_class._fields)
        ret = types.NamedUniTuple(types.float64, n, cls.instance_class)

        def codegen(context, builder, signature, args):
            arr = context.make_array(signature.args[1])(context, builder, args[1])
            values = [builder.load(cgutils.gep(builder, arr.data, i)) for i in range(n)]
            return context.make_tuple(builder, ret, values)
        return ret(cls, vector), codegen
    return unpack


def warm(name: str, fn: Callable[[], Any]) -> float:
    """Run ``fn`` (a call that triggers compilation or a cache load) once per process and
    record how long it took [s] under ``name`` (:func:`compile_times`) and how much of that
    numba spent compiling (:func:`compiled_during_warm`)."""
    if name in _compile_s:
        return 0.0
    t0, c0 = time.perf_counter(), compile_seconds()
    fn()
    _compile_s[name] = time.perf_counter() - t0
    _compiled_in[name] = compile_seconds() - c0
    if _numba is None:
        log.debug("%s: %s", name, status())
    return _compile_s[name]


def compiling() -> bool:
    """True while this thread is inside numba's compiler (a signal handler asks this: an
    exception raised there lands in a ctypes callback of llvmlite, which swallows it)."""
    if _numba is None:
        return False
    from numba.core.compiler_lock import global_compiler_lock
    return global_compiler_lock.is_locked()


def after_compile(fn: Callable[[], Any]) -> None:
    """Call ``fn`` from a helper thread once the compiler is free (e.g. to deliver a signal
    again, so that its handler runs outside the compiler)."""
    from numba.core.compiler_lock import global_compiler_lock

    def wait() -> None:
        with global_compiler_lock:
            pass
        fn()

    threading.Thread(target=wait, name="snake_mj-after-compile", daemon=True).start()


def compile_times() -> dict[str, float]:
    """Seconds each :func:`warm` call took in this process (compilation or cache load)."""
    return dict(_compile_s)


def compiled_during_warm() -> dict[str, float]:
    """Seconds of each :func:`warm` call spent in numba's compiler (0: loaded from the cache)."""
    return dict(_compiled_in)


def compile_seconds() -> float:
    """Seconds this process has spent in numba's compiler (cache loads not counted; 0 without
    numba)."""
    return _CLOCK.seconds + (time.perf_counter() - _CLOCK.t0 if _CLOCK.depth else 0.0)


def compiled_kernels() -> list[str]:
    """The kernels this process compiled (``module.name``, in order; cache loads not listed)."""
    return list(_CLOCK.kernels)


unpack = _unpack_intrinsic() if _numba is not None else _unpack_python
"""``unpack(cls, vector)``: the parameter set ``cls`` (:func:`params`) of a vector made by
:func:`pack`, inside a kernel (compiled: the vector's length is not checked; it is
``len(cls._fields)`` by construction)."""


if _numba is None and not _DISABLED:  # pragma: no cover
    log.warning("%s", status())
