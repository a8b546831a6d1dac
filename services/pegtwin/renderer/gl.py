"""Headless OpenGL setup: pick EGL or OSMesa before OpenGL is imported, and patch pyrender once.

PyOpenGL binds its platform (``PYOPENGL_PLATFORM``) at first import, so the choice
has to be made here, before anything imports ``OpenGL`` or ``pyrender``.  The
order is: an explicit argument (``--gl``), then ``$PEGTWIN_GL``, then the first
of EGL and OSMesa that can make a context on this machine.

The compatibility fixes pyrender 0.1.45 needs on numpy 2 and OSMesa live in
:func:`_apply_compat`, the one place they are applied; site-packages is never
edited.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
from functools import cache
from types import ModuleType
from typing import Any

BACKENDS = ("egl", "osmesa")
ENV = "PEGTWIN_GL"

_lock = threading.Lock()
_backend: str | None = None


class GLError(RuntimeError):
    """No usable offscreen OpenGL, or a backend asked for that cannot be had."""


@cache
def egl_works() -> bool:
    """True when EGL can create an OpenGL 3.3+ core context without a display (ctypes only, no PyOpenGL)."""
    try:
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
    except OSError:
        return False
    vp, i32 = ctypes.c_void_p, ctypes.c_int32
    egl.eglGetProcAddress.restype = vp
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    egl.eglInitialize.argtypes = [vp, ctypes.POINTER(i32), ctypes.POINTER(i32)]
    egl.eglChooseConfig.argtypes = [vp, ctypes.POINTER(i32), ctypes.POINTER(vp), i32, ctypes.POINTER(i32)]
    egl.eglCreateContext.restype = vp
    egl.eglCreateContext.argtypes = [vp, vp, vp, ctypes.POINTER(i32)]
    egl.eglDestroyContext.argtypes = [vp, vp]
    egl.eglBindAPI.argtypes = [ctypes.c_uint32]
    query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    get_display = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query or not get_display:
        return False
    query_devices = ctypes.CFUNCTYPE(i32, i32, ctypes.POINTER(vp), ctypes.POINTER(i32))(query)
    platform_display = ctypes.CFUNCTYPE(vp, ctypes.c_uint32, vp, vp)(get_display)
    n = i32(0)
    if not query_devices(0, None, ctypes.byref(n)) or n.value < 1:
        return False
    devices = (vp * n.value)()
    if not query_devices(n.value, devices, ctypes.byref(n)):
        return False
    display = platform_display(0x313F, devices[0], None)  # EGL_PLATFORM_DEVICE_EXT
    if not display:
        return False
    major, minor = i32(), i32()
    if not egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
        return False
    # No eglTerminate afterwards: the device display is shared by every context in the
    # process, and terminating it would break contexts made before or after this probe.
    # EGL_SURFACE_TYPE PBUFFER, EGL_RENDERABLE_TYPE OPENGL, EGL_DEPTH_SIZE 24, EGL_NONE
    cfg_attrs = (i32 * 7)(0x3033, 0x0001, 0x3040, 0x0008, 0x3025, 24, 0x3038)
    config, count = vp(), i32()
    if not egl.eglChooseConfig(display, cfg_attrs, ctypes.byref(config), 1, ctypes.byref(count)) or count.value < 1:
        return False
    if not egl.eglBindAPI(0x30A2):  # EGL_OPENGL_API
        return False
    # major 3, minor 3, core profile
    ctx_attrs = (i32 * 7)(0x3098, 3, 0x30FB, 3, 0x30FD, 0x1, 0x3038)
    context = egl.eglCreateContext(display, config, None, ctx_attrs)
    if not context:
        return False
    egl.eglDestroyContext(display, context)
    return True


@cache
def osmesa_works() -> bool:
    """True when libOSMesa loads and PyOpenGL is new enough to create a core context with it."""
    name = ctypes.util.find_library("OSMesa")
    for candidate in ([name] if name else []) + ["libOSMesa.so.8", "libOSMesa.so.6"]:
        try:
            lib = ctypes.CDLL(candidate)
        except OSError:
            continue
        return hasattr(lib, "OSMesaCreateContextAttribs") and _pyopengl_has_osmesa_attribs()
    return False


def _pyopengl_has_osmesa_attribs() -> bool:
    # PyOpenGL 3.1.0 (pyrender's pin) lacks OSMesaCreateContextAttribs; 3.1.10 has it.
    from importlib.metadata import PackageNotFoundError, version

    try:
        parts = version("PyOpenGL").split(".")
    except PackageNotFoundError:
        return False
    nums = tuple(int(p) for p in parts[:3] if p.isdigit())
    return nums >= (3, 1, 1)


def choose_backend(requested: str | None = None) -> str:
    """The backend to use: ``requested``, else ``$PEGTWIN_GL``, else EGL when it works, else OSMesa."""
    want = (requested or os.environ.get(ENV) or "auto").strip().lower()
    if want not in (*BACKENDS, "auto"):
        source = "" if requested else f" in ${ENV}"
        raise GLError(f"unknown GL backend {want!r}{source} (choose egl, osmesa or auto)")
    already = os.environ.get("PYOPENGL_PLATFORM") if "OpenGL" in sys.modules else None
    if already is not None:
        if want not in ("auto", already):
            raise GLError(f"OpenGL was already imported for {already!r}; cannot switch to {want!r} in this process")
        if already in BACKENDS:
            return already
        raise GLError(f"OpenGL was already imported with PYOPENGL_PLATFORM={already!r}; need egl or osmesa")
    if want == "egl":
        if not egl_works():
            raise GLError("EGL cannot create an OpenGL context here (install libegl1 and libegl-mesa0)")
        return "egl"
    if want == "osmesa":
        if not osmesa_works():
            raise GLError("OSMesa is not usable here (install libosmesa6 and PyOpenGL>=3.1.1)")
        return "osmesa"
    if egl_works():
        return "egl"
    if osmesa_works():
        return "osmesa"
    raise GLError("no offscreen OpenGL: neither EGL nor OSMesa can create a context (install libegl-mesa0)")


def init(requested: str | None = None) -> str:
    """Choose the backend once per process, import pyrender on it and apply the compatibility fixes."""
    global _backend
    with _lock:
        if _backend is not None:
            if requested and requested.lower() not in ("auto", _backend):
                raise GLError(f"GL backend already set to {_backend!r}; cannot switch to {requested!r}")
            return _backend
        backend = choose_backend(requested)
        os.environ["PYOPENGL_PLATFORM"] = backend
        import OpenGL

        if backend == "egl":
            import OpenGL.EGL  # PyOpenGL's EGL module cannot be imported without error checks
        # PyOpenGL calls glGetError after every GL call unless told not to (~280 extra calls a
        # frame here); the flag is read as OpenGL.GL is imported, just below.  PEGTWIN_GL_DEBUG=1
        # keeps the checks (the tests run each backend with it).
        OpenGL.ERROR_CHECKING = os.environ.get("PEGTWIN_GL_DEBUG", "") not in ("", "0")
        _apply_compat()
        _import_pyrender()
        _backend = backend
        return backend


def backend() -> str:
    """The backend in use (initialising with the default choice when nothing chose yet)."""
    return init(None)


def load() -> ModuleType:
    """The pyrender module, on the chosen backend with the fixes applied."""
    init(None)
    import pyrender

    module: ModuleType = pyrender
    return module


def _import_pyrender() -> None:
    """Import pyrender (after the platform is set) without pulling in scipy.

    pyrender imports trimesh, and trimesh imports scipy (a large share of the renderer's
    memory budget, see bench/renderer.py) only for optional features pyrender never uses
    here; scipy is a soft dependency trimesh does without.  So scipy is hidden for the
    duration of this one import (when nothing imported it before), then made importable
    again for any other code in the process.
    """
    hide = "scipy" not in sys.modules
    if hide:
        sys.modules["scipy"] = None  # type: ignore[assignment]
    try:
        import pyrender  # noqa: F401
    finally:
        if hide and sys.modules.get("scipy", 0) is None:
            del sys.modules["scipy"]


def _apply_compat() -> None:
    """Two small, idempotent patches pyrender 0.1.45 needs here.

    1. numpy 2 removed ``np.infty``; pyrender's ``Mesh.bounds`` uses it (reached
       when directional shadows are on), so the old alias is restored.
    2. With OSMesa, ``OpenGL.contextdata.getContext()`` returns a fresh ctypes
       pointer object per call.  pyrender keys its shader cache on it (and PyOpenGL
       its per-context storage), so every draw recompiled shaders and memory grew
       by gigabytes.  The wrapper turns a pointer into its integer address, which
       is stable for the context's lifetime; EGL already returns an integer.
    """
    import numpy as np

    if "infty" not in np.__dict__:
        np.infty = np.inf  # type: ignore[attr-defined]

    import OpenGL.contextdata as contextdata

    original = contextdata.getContext
    if getattr(original, "_pegtwin_int_key", False):
        return

    def get_context(context: Any = None) -> Any:
        ctx = original(context)
        if isinstance(ctx, ctypes._Pointer):
            return ctypes.cast(ctx, ctypes.c_void_p).value
        return ctx

    get_context._pegtwin_int_key = True  # type: ignore[attr-defined]
    get_context.__doc__ = original.__doc__
    contextdata.getContext = get_context
