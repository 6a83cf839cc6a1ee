"""Numba's on-disk cache, keyed by the source of every pneumpc kernel (issue 13).

Numba caches a compiled function under ``__pycache__`` and invalidates it
when *its own* source file changes (numba >= 0.60 stamps it with the file's
content hash). It does not notice edits to the kernels a function calls from
other files: the plant's sub-step loop (``plant/_kernel.py``) and the
prediction (``control/predict_nb.py``) inline the model kernels of
:mod:`pneumpc.models` (:mod:`pneumpc.models.inline`), and a cached caller
keeps the compiled code of the callee it was built with, so an edited formula
in ``models/`` could run stale, silently.

Here pneumpc's functions get a cache locator whose *source stamp* is numba's
stamp of the function's own file **plus a hash of every pneumpc source file
that compiles functions with numba** (the only places a compiled function
can call into), of ``modes.py``, and of every pneumpc module those import at module
level, transitively (their globals are compile-time constants, e.g. the
state layout of ``control/layout.py``; :func:`hashed_files`). Any
edit to any kernel therefore invalidates every pneumpc cache entry, and the
next call recompiles and rewrites it; unchanged sources load from the cache
exactly as before. The locator is otherwise numba's own (the in-tree
``__pycache__``, ``NUMBA_CACHE_DIR`` when set, the user-wide cache for a
read-only install), so concurrent compiles by several processes (Dask
workers) use numba's own atomic index writes; processes that run the same
sources agree on the stamp, so they share one entry. Functions outside
pneumpc are not affected (the locator declines them).

Cost: finding and hashing those ~20 files reads the package's sources once
per process, when the first pneumpc kernel is decorated (~10 ms; nothing at ``import
pneumpc``). :func:`install` is called from ``pneumpc/__init__.py``; it hooks
into numba only once numba is imported (it does not import numba itself). A
user-set ``NUMBA_CACHE_LOCATOR_CLASSES`` replaces numba's locator list and so
this one too.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.util
import os
import re
import sys
from typing import Any

__all__ = ["install", "source_hash", "hashed_files", "cold_kernels"]

_PKG = os.path.dirname(os.path.abspath(__file__))
#: files hashed although they do not import numba (compile-time constants of kernels)
_EXTRA = ("modes.py",)
_HASH: str | None = None


#: module-level ``from pneumpc.x import a, b`` / ``import pneumpc.x`` (names may be parenthesised)
_FROM = re.compile(rb"^from[ \t]+pneumpc((?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(rb"^import[ \t]+pneumpc((?:\.\w+)+)", re.M)


def _defines_kernels(data: bytes) -> bool:
    """Source that compiles functions with numba (njit/jit/vectorize decorators)."""
    return (b"import numba" in data or b"from numba" in data) and (
        b"njit" in data or b"jit(" in data or b"vectorize" in data or b"cfunc" in data)


def _module_file(parts: list[str]) -> str | None:
    """Package-relative file of module ``pneumpc.<parts>`` (a package's ``__init__`` re-exports
    only, and is not followed)."""
    rel = "/".join(parts) + ".py"
    return rel if parts and os.path.isfile(os.path.join(_PKG, rel)) else None


def _dependencies(data: bytes) -> set[str]:
    """Files of the pneumpc modules a source imports at module level."""
    deps = set()
    for m in _IMPORT.finditer(data):
        f = _module_file(m.group(1).decode().strip(".").split("."))
        if f:
            deps.add(f)
    for m in _FROM.finditer(data):
        parts = [p for p in m.group(1).decode().split(".") if p]
        f = _module_file(parts)
        if f:
            deps.add(f)
        for name in re.findall(rb"\w+", m.group(2)):  # submodules: from pneumpc.models import pump
            g = _module_file(parts + [name.decode()])
            if g:
                deps.add(g)
    return deps


def hashed_files() -> list[str]:
    """Package-relative paths of the sources whose content keys the cache.

    Every file that compiles functions with numba, ``modes.py``, and,
    transitively, every pneumpc module those import at module level (their
    globals are compile-time constants of the kernels, e.g. the state layout
    of ``control/layout.py``); package ``__init__`` files only re-export and
    are not followed.
    """
    todo = list(_EXTRA)
    for root, dirs, files in os.walk(_PKG):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
        for name in sorted(files):
            if not name.endswith(".py"):
                continue
            path = os.path.join(root, name)
            try:
                with open(path, "rb") as fh:
                    data = fh.read()
            except OSError:  # pragma: no cover - a file removed while walking
                continue
            if _defines_kernels(data):
                todo.append(os.path.relpath(path, _PKG).replace(os.sep, "/"))
    seen: set[str] = set()
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        try:
            with open(os.path.join(_PKG, rel), "rb") as fh:
                todo.extend(_dependencies(fh.read()) - seen)
        except OSError:  # pragma: no cover
            continue
    return sorted(seen)


def source_hash() -> str:
    """SHA-256 (hex, 20 digits) of the kernel sources (:func:`hashed_files`), once per process."""
    global _HASH
    if _HASH is None:
        h = hashlib.sha256()
        for rel in hashed_files():
            with open(os.path.join(_PKG, rel), "rb") as fh:
                h.update(rel.encode() + b"\0" + fh.read() + b"\0")
        _HASH = h.hexdigest()[:20]
    return _HASH


def _inside(py_file: str) -> bool:
    return os.path.abspath(py_file).startswith(_PKG + os.sep)


def _make_locator() -> type:
    from numba.core import caching

    class _KeyedStamp:
        def get_source_stamp(self) -> Any:
            return (super().get_source_stamp(), "pneumpc-kernels", source_hash())  # type: ignore[misc]

    class UserProvided(_KeyedStamp, caching.UserProvidedCacheLocator):
        pass

    class InTree(_KeyedStamp, caching.InTreeCacheLocator):
        pass

    class UserWide(_KeyedStamp, caching.UserWideCacheLocator):
        pass

    class PneumpcCacheLocator(caching._CacheLocator):
        """Numba's locators for pneumpc's files, stamped with :func:`source_hash`."""

        _pneumpc = True

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if not _inside(py_file):
                return None
            for loc_cls in (UserProvided, InTree, UserWide):
                loc = loc_cls.from_function(py_func, py_file)
                if loc is not None:
                    return loc
            return None

    return PneumpcCacheLocator


def _patch_numba() -> None:
    from numba.core import caching

    classes = caching.CacheImpl._locator_classes
    if not any(getattr(c, "_pneumpc", False) for c in classes):
        classes.insert(0, _make_locator())


class _NumbaImportHook(importlib.abc.MetaPathFinder):
    """One-shot finder: lets numba import normally, then patches its locator list."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "numba":
            return None
        try:
            sys.meta_path.remove(self)
        except ValueError:  # pragma: no cover - removed by a concurrent import
            return None
        spec = importlib.util.find_spec("numba")
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_and_patch(module: Any) -> None:
            exec_module(module)
            _patch_numba()

        loader.exec_module = exec_and_patch  # type: ignore[method-assign]
        return spec


def cold_kernels() -> list[str]:
    """Cached pneumpc kernels (``cache=True``) imported so far that have nothing valid on disk.

    A kernel is cold when numba's cache index for it is missing or carries another source stamp
    (:func:`source_hash` changed): its first call compiles (seconds to a minute each on a cold
    clone) instead of loading. Used to announce the "compiling kernels (first run only)" stage
    (issue 18, D-P12). Reads numba's private cache index; if that API is absent, every kernel
    counts as cold (the stage is then announced although it may be quick). Does not import numba:
    with numba not imported yet nothing is compiled or cached, and the list is empty.

    Returns
    -------
    list of str
        ``module.function`` of each cold kernel.
    """
    if "numba" not in sys.modules:
        return []
    from numba.core.dispatcher import Dispatcher

    cold = []
    for name, mod in list(sys.modules.items()):
        if not (name == "pneumpc" or name.startswith("pneumpc.")) or mod is None:
            continue
        for attr, obj in list(vars(mod).items()):
            if not isinstance(obj, Dispatcher) or getattr(obj, "__module__", None) != name:
                continue
            cache = getattr(obj, "_cache", None)
            cache_file = getattr(cache, "_cache_file", None)
            if cache_file is None:  # NullCache: cache=False, compiled every process by design
                continue
            if obj.overloads:        # compiled or loaded in this process already
                continue
            try:
                warm = bool(cache_file._load_index())
            except Exception:  # noqa: BLE001 - numba internals changed: assume the worst
                warm = False
            if not warm:
                cold.append(f"{name}.{attr}")
    return cold


def install() -> None:
    """Key the numba cache of pneumpc's kernels by their source (now, or when numba is imported)."""
    if "numba" in sys.modules:
        _patch_numba()
    elif not any(isinstance(f, _NumbaImportHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _NumbaImportHook())
