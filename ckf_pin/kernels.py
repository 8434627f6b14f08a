"""Compiled kernels: the one decorator of every numba function in the package.

``@kernel`` marks a function compiled in numba's nopython mode (cached on disk).
Called from Python, a kernel runs the ahead-of-time build of the same source
(``ckf-pin build-kernels``, :mod:`ckf_pin.kernel_build`) when one exists for
this source, these library versions and these argument types; a run then never
imports numba, whose import and cache loading cost about 0.6 s of every
``ckf-pin run``. Otherwise (no build, an edited source, other argument types,
``CKF_PIN_KERNELS=jit``, or ``NUMBA_DISABLE_JIT=1`` for plain Python) numba
compiles the kernel on first use, as before.
Both are numba's compilation of the same Python source: results are identical
(tests/test_kernels.py).

Until numba is needed, a kernel is a :class:`Kernel` object; the first call that
needs numba turns every kernel into a numba dispatcher (:func:`use_numba`) and
puts the dispatchers in the modules' namespaces, so compiled code calls compiled
code.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, overload

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_MODULES = ("conventions", "ckf", "leg", "preprocessing", "smoother", "smoothing")
"""Modules of ``ckf_pin`` that define kernels (their source is what a build is keyed on)."""

ENV_MODE = "CKF_PIN_KERNELS"
"""``jit``: never use an ahead-of-time build."""
ENV_DIR = "CKF_PIN_KERNEL_DIR"
"""Where builds are kept (default: :func:`default_kernel_dir`)."""

_REGISTRY: dict[str, Kernel] = {}
_NUMBA: dict[str, Any] = {}  # "njit" once numba is in use
_AOT: dict[str, Any] = {}  # "loaded": (module, exports) or None, once looked up


class Kernel:
    """A numba function not yet compiled in this process (see the module docstring)."""

    def __init__(self, py_func: Callable[..., Any], inline: bool = False) -> None:
        self.py_func = py_func
        self.inline = inline
        self.key = f"{py_func.__module__}.{py_func.__qualname__}"
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__doc__ = py_func.__doc__
        self.__module__ = py_func.__module__
        self.__wrapped__ = py_func
        self.dispatcher: Any = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.dispatcher is None and not kwargs:
            compiled = _aot_function(self.key, args)
            if compiled is not None:
                return compiled(*args)
        use_numba()
        return self.dispatcher(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<kernel {self.key}>"


@overload
def kernel(func: F) -> F: ...


@overload
def kernel(*, inline: bool = ...) -> Callable[[F], F]: ...


def kernel(func: Any = None, *, inline: bool = False) -> Any:
    """Mark ``func`` as a kernel (nopython, cached); see the module docstring.

    ``@kernel(inline=True)`` marks a small helper that numba inlines into every
    kernel calling it (``inline="always"``): no call, and none of the reference
    counting of the arrays passed to it, which dominated the filter's time
    (``benchmarks/speed.py``). A Python call of it still runs it on its own.
    """
    if func is None:
        return lambda f: _register(f, inline)
    return _register(func, inline)


def _register(func: Callable[..., Any], inline: bool) -> Any:
    k = Kernel(func, inline)
    _REGISTRY[k.key] = k
    if "njit" in _NUMBA:  # numba already in use: a dispatcher straight away
        k.dispatcher = _compiled(_NUMBA["njit"], k)
        return k.dispatcher
    return k


def _compiled(njit: Callable[..., Any], k: Kernel) -> Any:
    """numba's dispatcher of kernel ``k``, cached on disk where numba can write (else compiled in every process)."""
    options: dict[str, Any] = {"inline": "always"} if k.inline else {}
    try:
        return njit(cache=True, **options)(k.py_func)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available" (no writable place)
        if "cannot cache" not in str(exc):
            raise
        return njit(**options)(k.py_func)


def use_numba() -> None:
    """Make every kernel a numba dispatcher and put the dispatchers in the modules' namespaces."""
    if "njit" in _NUMBA:
        return
    from numba import njit

    _NUMBA["njit"] = njit
    for k in _REGISTRY.values():
        k.dispatcher = _compiled(njit, k)
    by_kernel = {id(k): k.dispatcher for k in _REGISTRY.values()}
    for name, module in list(sys.modules.items()):
        if not (name == "ckf_pin" or name.startswith("ckf_pin.")) or module is None:
            continue
        space = vars(module)
        for attr, value in list(space.items()):
            if isinstance(value, Kernel) and id(value) in by_kernel:
                space[attr] = by_kernel[id(value)]


# --------------------------------------------------------------------------- the ahead-of-time build
def default_kernel_dir() -> Path:
    """The package's ``__pycache__/aot`` if writable, else the user's cache (``$XDG_CACHE_HOME/ckf-pin``)."""
    here = Path(__file__).resolve().parent / "__pycache__" / "aot"
    probe = here if here.exists() else here.parent if here.parent.exists() else here.parent.parent
    if os.access(probe, os.W_OK):
        return here
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "ckf-pin" / "aot"


def kernel_dir() -> Path:
    """Where builds are kept: ``$CKF_PIN_KERNEL_DIR`` or :func:`default_kernel_dir`."""
    given = os.environ.get(ENV_DIR)
    return Path(given) if given else default_kernel_dir()


def _version(package: str) -> str:
    """A package's version text, from its ``_version.py`` or ``__init__.py`` bytes (without importing it or
    importlib.metadata, which costs 15 ms of every run)."""
    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        return "none"
    folder = Path(spec.origin).parent
    for name in ("_version.py", "__init__.py"):
        if (folder / name).is_file():
            return hashlib.sha256((folder / name).read_bytes()).hexdigest()[:16]
    return "unknown"


def source_tag() -> str:
    """Hash of the kernels' source, Python, numpy and numba versions and the platform (16 hex digits)."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in KERNEL_MODULES:
        h.update(name.encode())
        h.update((here / f"{name}.py").read_bytes())
    h.update(f"{sys.version}|{sys.platform}|{np.__version__}|{_version('numba')}|{_version('llvmlite')}".encode())
    return h.hexdigest()[:16]


def build_name(tag: str) -> str:
    """Module name of the build for a source tag (its file: ``<name>.<extension suffix>``, manifest ``<name>.json``)."""
    return f"ckf_kernels_{tag}"


def _load() -> tuple[Any, dict[str, list[dict]]] | None:
    if "loaded" in _AOT:
        return _AOT["loaded"]
    _AOT["loaded"] = None
    if os.environ.get(ENV_MODE, "").lower() == "jit" or os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return None  # asked for numba, or for plain Python (debugging)
    name = build_name(source_tag())
    directory = kernel_dir()
    manifest = directory / f"{name}.json"
    if not manifest.is_file():
        return None
    try:
        exports = json.loads(manifest.read_text())["exports"]
        library = directory / exports.pop("__file__")
        loader = importlib.machinery.ExtensionFileLoader(name, str(library))
        spec = importlib.util.spec_from_file_location(name, library, loader=loader)
        assert spec is not None
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except (OSError, ImportError, ValueError, KeyError, AssertionError):
        return None  # an unreadable build is no build: numba compiles
    _AOT["loaded"] = (module, exports)
    return _AOT["loaded"]


def aot_status() -> str:
    """One line: which ahead-of-time build this process uses, or why none."""
    if os.environ.get(ENV_MODE, "").lower() == "jit":
        return f"ahead-of-time kernels off ({ENV_MODE}=jit): numba compiles on first use"
    loaded = _load()
    name = build_name(source_tag())
    if loaded is None:
        return (f"no ahead-of-time kernels for this source ({name} in {kernel_dir()}): numba compiles on first use; "
                "`ckf-pin build-kernels` builds them")
    return f"ahead-of-time kernels {name} ({sum(len(v) for v in loaded[1].values())} exports) in {kernel_dir()}"


def reset() -> None:
    """Forget the looked-up build (tests; after ``build-kernels`` in the same process)."""
    _AOT.clear()


def _matches(spec: list, value: Any) -> bool:
    kind = spec[0]
    if kind == "array":
        _, dtype, ndim, layout, mutable = spec
        return (isinstance(value, np.ndarray) and value.dtype.str == dtype and value.ndim == ndim
                and (layout == "A" or (layout == "C" and value.flags.c_contiguous)
                     or (layout == "F" and value.flags.f_contiguous))
                and bool(value.flags.writeable) == mutable and value.flags.aligned)
    if kind == "int":
        return isinstance(value, (int, np.int64)) and not isinstance(value, (bool, np.bool_))
    if kind == "float":
        return isinstance(value, (float, np.float64))
    if kind == "bool":
        return isinstance(value, (bool, np.bool_))
    if kind == "tuple":
        cls = type(value)
        return (f"{cls.__module__}.{cls.__qualname__}" == spec[1] and len(value) == len(spec[2])
                and all(_matches(s, v) for s, v in zip(spec[2], value, strict=True)))
    return False


def _aot_function(key: str, args: tuple) -> Callable[..., Any] | None:
    loaded = _load()
    if loaded is None:
        return None
    module, exports = loaded
    for export in exports.get(key, ()):
        specs = export["args"]
        if len(specs) == len(args) and all(_matches(s, a) for s, a in zip(specs, args, strict=True)):
            return getattr(module, export["name"])
    return None
