"""The process around the numbers: JAX's compilation cache, the versions a result records, Ctrl-C.

* :func:`enable_compilation_cache`: JAX's persistent compilation cache in :func:`cache_dir`
  (``$MFSMC_JAX_CACHE``, default ``~/.cache/mfsmc_jax``; ``off`` disables it), so a second run of
  the same static configuration loads its kernels instead of compiling them.
* :func:`versions`: what a results folder records (Python, this package, JAX, jaxlib, NumPy, the
  device); :func:`build_versions`: the part of it that must agree for identical numbers.
* :func:`build_digest`: a hash of the package sources behind a stored result (the modules it
  names and every module of the package they import), which benchmarks store beside their
  numbers and tests compare with the build under test.
* :func:`run_interruptibly` and :class:`Interrupted`: the one Ctrl-C protocol. A long call runs in
  a worker thread; the first Ctrl-C lets it finish and raises :class:`Interrupted` carrying its
  result (``finished``), a second gives it up (``finished`` false, no value).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

CACHE_ENV = "MFSMC_JAX_CACHE"
DEFAULT_CACHE_DIR = "~/.cache/mfsmc_jax"


def cache_dir() -> Path | None:
    """The cache folder (``$MFSMC_JAX_CACHE`` or ``~/.cache/mfsmc_jax``), None when set to ``off``."""
    setting = os.environ.get(CACHE_ENV, "").strip()
    if setting.lower() == "off":
        return None
    return Path(setting or DEFAULT_CACHE_DIR).expanduser()


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache in :func:`cache_dir`; returns the folder, or None
    when disabled. Every compile is cached, however short or small."""
    import jax

    folder = cache_dir()
    if folder is None:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


def build_versions() -> dict[str, str]:
    """The versions that must agree between two processes for bit-identical flights:
    ``{"mfsmc-jax", "jax", "jaxlib", "numpy", "scipy"}`` (NumPy and SciPy compute the random
    axes' values from their uniforms, on the worker that flies them)."""
    import jax
    import jaxlib
    import numpy as np
    import scipy

    from mfsmc_jax import __version__

    return {
        "mfsmc-jax": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.version.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def source_files(modules: Sequence[str]) -> list[Path]:
    """The package's source files behind ``modules`` (dotted names, ``mfsmc_jax.analysis.rare``):
    each module, its parent packages' ``__init__.py`` and, transitively, every ``mfsmc_jax``
    module it imports (at module level or inside functions, read from the source with ``ast``,
    not by importing), sorted."""
    import ast

    root = Path(__file__).resolve().parent.parent

    def path_of(name: str) -> Path | None:
        base = root.joinpath(*name.split("."))
        for p in (base / "__init__.py", base.with_suffix(".py")):
            if p.is_file():
                return p
        return None

    seen: dict[Path, None] = {}
    todo = list(modules)
    while todo:
        name = todo.pop()
        path = path_of(name)
        if path is None or path in seen:
            continue
        seen[path] = None
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        package = name if path.name == "__init__.py" else ".".join(parts[:-1])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                todo += [base] + [f"{base}.{a.name}" for a in node.names]
        todo = [m for m in todo if m == "mfsmc_jax" or m.startswith("mfsmc_jax.")]
    return sorted(seen)


def build_digest(modules: Sequence[str], files: Sequence[str] = ()) -> str:
    """The build digest of a stored result: SHA-256 (first 16 hex digits) of the relative path
    and the bytes of each of :func:`source_files` ``(modules)`` and of ``files`` (paths relative
    to the repository, e.g. the benchmark script that made the result). Equal digests: the same
    code made the numbers (library versions are recorded beside it, :func:`build_versions`)."""
    import hashlib

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in [*source_files(modules), *sorted(root / f for f in files)]:
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_stamp(modules: Sequence[str], files: Sequence[str] = ()) -> dict[str, Any]:
    """What a benchmark stores beside its numbers: ``{"digest", "modules", "files",
    "source_files", "versions"}`` (:func:`build_digest`, the count of sources behind it)."""
    return {
        "digest": build_digest(modules, files),
        "modules": list(modules),
        "files": list(files),
        "source_files": len(source_files(modules)) + len(files),
        "versions": build_versions(),
    }


def versions() -> dict[str, str]:
    """Versions of Python, this package and its numerical dependencies, and the JAX device
    (``{"mfsmc_jax", "python", "jax", "jaxlib", "numpy", "device"}``), as results record them."""
    import platform

    import jax
    import jaxlib
    import numpy as np

    from mfsmc_jax import __version__

    return {
        "mfsmc_jax": __version__,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.version.__version__,
        "numpy": np.__version__,
        "device": f"{jax.default_backend()}: {jax.devices()[0].device_kind}",
    }


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_interruptibly` (or a loop of such calls).

    ``finished``: the call in flight completed after the first Ctrl-C and ``value`` is its result
    (a caller may save it, or replace ``value`` by what it made of it before re-raising); false:
    it was given up by a second Ctrl-C and ``value`` is None.
    """

    def __init__(self, finished: bool, value: Any = None):
        super().__init__("finished the call in flight" if finished else "gave up the call in flight")
        self.finished = finished
        self.value = value


def finished_value(error: BaseException) -> tuple[bool, Any]:
    """``(True, value)`` for an :class:`Interrupted` whose call finished, ``(False, None)`` for any
    other Ctrl-C."""
    if isinstance(error, Interrupted) and error.finished:
        return True, error.value
    return False, None


def run_interruptibly(fn: Callable[[], T], describe: Callable[[], str], log: Callable[[str], None]) -> T:
    """``fn()`` in a worker thread while the main thread stays responsive to Ctrl-C.

    The first Ctrl-C logs what it waits for (``describe()``) and lets ``fn`` finish, then raises
    ``Interrupted(finished=True, value=fn())``; a second raises ``Interrupted(finished=False)`` at
    once (the thread is a daemon and is abandoned). An exception of ``fn`` is re-raised here.
    """
    box: dict[str, Any] = {}
    done = threading.Event()  # not Thread.join: a Ctrl-C inside join() can corrupt is_alive()

    def work():
        try:
            box["value"] = fn()
        except BaseException as e:  # re-raised in the main thread
            box["error"] = e
        finally:
            done.set()

    threading.Thread(target=work, name="mfsmc-work", daemon=True).start()
    stopping = False
    while not done.is_set():
        try:
            done.wait(0.2)
        except KeyboardInterrupt:
            if stopping:
                raise Interrupted(finished=False) from None
            stopping = True
            log(f"\nstopping: waiting for {describe()} to finish and be saved; Ctrl-C again to stop now")
    if "error" in box:
        raise box["error"]
    if stopping:
        raise Interrupted(finished=True, value=box["value"])
    return box["value"]
