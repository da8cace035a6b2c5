"""Headless OpenGL for the video: the explicit choice of mujoco's backend (``MUJOCO_GL``).

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported in a process, so the choice must be
made before that: :func:`select_gl_backend` at a program's start. Importing this module (or any
video module) changes nothing; it imports neither mujoco nor PyOpenGL.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging
import os
import sys

__all__ = ["select_gl_backend", "choose_gl_backend", "gl_note", "egl_devices",
           "hardware_egl_device"]

log = logging.getLogger(__name__)

_EGL_PLATFORM_DEVICE_EXT = 0x313F
_chosen: str | None = None  # what select_gl_backend set, for the error messages


def egl_device_display_works() -> bool:
    """Whether an EGL device display can be initialised (what mujoco's EGL backend needs),
    probed with ctypes so that neither mujoco nor PyOpenGL binds a platform."""
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        gpa = lib.eglGetProcAddress
        gpa.restype, gpa.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        query_ptr, display_ptr = gpa(b"eglQueryDevicesEXT"), gpa(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return False
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                 ctypes.POINTER(ctypes.c_int))(query_ptr)
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                       ctypes.c_void_p)(display_ptr)
        lib.eglInitialize.restype = ctypes.c_uint
        lib.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.eglTerminate.argtypes = [ctypes.c_void_p]
        n = ctypes.c_int(0)
        if not query(0, None, ctypes.byref(n)) or n.value < 1:
            return False
        devices = (ctypes.c_void_p * n.value)()
        if not query(n.value, devices, ctypes.byref(n)):
            return False
        for dev in devices[:n.value]:
            display = get_display(_EGL_PLATFORM_DEVICE_EXT, dev, None)
            major, minor = ctypes.c_int(), ctypes.c_int()
            if display and lib.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
                lib.eglTerminate(display)
                return True
    except (OSError, AttributeError, TypeError, ValueError):
        return False
    return False


_EGL_EXTENSIONS = 0x3055
_EGL_CUDA_DEVICE_NV = 0x323A


@functools.lru_cache(maxsize=None)
def egl_devices() -> tuple[dict, ...]:
    """The EGL devices in EGL's order, probed with ctypes (nothing bound): per device its
    ``index``, ``software`` (Mesa's software rasterizer, ``EGL_MESA_device_software``) and
    ``cuda`` (the CUDA id the driver gives it, or None). Empty when EGL has no device API."""
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        gpa = lib.eglGetProcAddress
        gpa.restype, gpa.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        ptrs = [gpa(n) for n in (b"eglQueryDevicesEXT", b"eglQueryDeviceStringEXT",
                                 b"eglQueryDeviceAttribEXT")]
        if not ptrs[0]:
            return ()
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                 ctypes.POINTER(ctypes.c_int))(ptrs[0])
        n = ctypes.c_int(0)
        if not query(0, None, ctypes.byref(n)) or n.value < 1:
            return ()
        devices = (ctypes.c_void_p * n.value)()
        if not query(n.value, devices, ctypes.byref(n)):
            return ()
        string = ctypes.CFUNCTYPE(ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int)(ptrs[1]) \
            if ptrs[1] else None
        attrib = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p, ctypes.c_int,
                                  ctypes.POINTER(ctypes.c_ssize_t))(ptrs[2]) if ptrs[2] else None
        out = []
        for i, dev in enumerate(devices[:n.value]):
            ext = (string(dev, _EGL_EXTENSIONS) or b"").decode("ascii", "replace") \
                if string else ""
            cuda, value = None, ctypes.c_ssize_t(-1)
            if attrib and attrib(dev, _EGL_CUDA_DEVICE_NV, ctypes.byref(value)):
                cuda = int(value.value)
            out.append({"index": i, "software": "EGL_MESA_device_software" in ext,
                        "cuda": cuda})
        return tuple(out)
    except (OSError, AttributeError, TypeError, ValueError):
        return ()


def hardware_egl_device() -> int | None:
    """The ``MUJOCO_EGL_DEVICE_ID`` that makes mujoco draw on a GPU, when it would not by
    itself: the first non-software EGL device's index, when no device gives a CUDA id (with
    CUDA ids mujoco puts those devices first itself) and the first device is software.
    None: nothing to set."""
    devs = egl_devices()
    if not devs or any(d["cuda"] is not None for d in devs) or not devs[0]["software"]:
        return None
    return next((d["index"] for d in devs if not d["software"]), None)


def osmesa_present() -> bool:
    """Whether libOSMesa can be found."""
    return ctypes.util.find_library("OSMesa") is not None


@functools.lru_cache(maxsize=None)
def _probe() -> str:
    if egl_device_display_works():
        return "egl"
    return "osmesa" if osmesa_present() else "egl"


def choose_gl_backend() -> str:
    """The headless backend for a process that has no ``MUJOCO_GL``: ``"egl"`` when an EGL
    device display initialises (a GPU driver or Mesa's software EGL), else ``"osmesa"`` when
    libOSMesa is installed, else ``"egl"`` (its error then names what is missing). Probed once
    per process; changes nothing."""
    return _probe()


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` to :func:`choose_gl_backend` when it is unset; return the backend
    ``MUJOCO_GL`` now names. With EGL, a GPU is preferred to Mesa's software device
    (:func:`prefer_hardware_egl`); :attr:`FrameRenderer.gl_renderer
    <snake_mj.presentation.video.render.FrameRenderer.gl_renderer>` says which one draws.

    Call it before the first ``import mujoco`` of the process (a program's start-up, a test
    session's setup). A ``MUJOCO_GL`` already set, by the user or by an earlier call, is never
    changed, so calling it again is harmless. Called after mujoco was imported with
    ``MUJOCO_GL`` unset, it still sets the variable (the video worker processes inherit it)
    but this process keeps mujoco's default backend (GLFW, which needs a display): a warning
    is logged.
    """
    global _chosen
    current = os.environ.get("MUJOCO_GL")
    if current is not None:
        if current == "egl":
            prefer_hardware_egl()
        return current
    backend = choose_gl_backend()
    os.environ["MUJOCO_GL"] = backend
    _chosen = backend
    if backend == "egl":
        prefer_hardware_egl()
    if "mujoco" in sys.modules:
        log.warning("MUJOCO_GL=%r set after mujoco was imported: this process keeps mujoco's "
                    "default OpenGL backend (GLFW, which needs a display); call "
                    "select_gl_backend() before the first import of mujoco", backend)
    return backend


def prefer_hardware_egl() -> int | None:
    """Set ``MUJOCO_EGL_DEVICE_ID`` to :func:`hardware_egl_device` (a GPU over Mesa's software
    device) unless it is set; return the id set, or None."""
    if "MUJOCO_EGL_DEVICE_ID" in os.environ:
        return None
    dev = hardware_egl_device()
    if dev is not None:
        os.environ["MUJOCO_EGL_DEVICE_ID"] = str(dev)
        log.info("MUJOCO_EGL_DEVICE_ID=%d: the first hardware EGL device", dev)
    return dev


def gl_note() -> str:
    """How ``MUJOCO_GL`` came to be what it is, for error messages."""
    current = os.environ.get("MUJOCO_GL")
    if current is None:
        return ("MUJOCO_GL is unset, so mujoco uses its default backend (GLFW, which needs a "
                "display); snake_mj.presentation.video.select_gl_backend() picks a headless one")
    if _chosen is not None and current == _chosen:
        return f"MUJOCO_GL={current!r} was chosen by select_gl_backend()"
    return f"MUJOCO_GL={current!r} was set by the environment"
