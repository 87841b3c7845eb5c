"""Plugin control laws: laws that live in a module of the user's, loaded by name at run time.

A plugin is a Python module (an importable name, a path to a ``.py`` file, or the name of an entry
point of the group ``mfsmc_jax.laws`` that an installed package declares) whose attribute ``LAWS``
is a sequence of :class:`~mfsmc_jax.controllers.common.ControlLaw` (or ``LAW``, one of them). Each
law keeps the shipped laws' protocol (``init``, ``step``, ``diagnostics``, optional ``linear``
tags) and adds its gains: ``gains``, a NamedTuple class whose fields all have float defaults, and
``limits``, the allowed range of each (:class:`~mfsmc_jax.params.Interval`, by gain name or
fnmatch pattern). Loading registers the law in :data:`mfsmc_jax.controllers.LAWS` under its name,
with its gain group ``laws.<name>`` first among its groups, and its limits in
:data:`mfsmc_jax.params.LAW_LIMITS`; a scenario that lists the plugin (``plugins = [...]``) gets
the gains' defaults in ``params.laws.<name>`` (:func:`laws_record`), where scenario files, sweep
axes, tune and margin address them as ``laws.<name>.<gain>``.

The law is looked up by name when a flight kernel is traced (``controllers.get``), never inside
the kernel, so a registry costs the shipped laws nothing per tick.

Provenance (:func:`provenance`): each plugin's spec, module, file, version (the module's
``__version__``, else its distribution's) and the SHA-256 of its source file; a sweep's manifest
records it and ``--resume`` refuses a folder whose plugin source has changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax.controllers import LAWS
from mfsmc_jax.controllers.common import ControlLaw
from mfsmc_jax.params import LAW_LIMITS, Interval, record

ENTRY_POINT_GROUP = "mfsmc_jax.laws"
SHIPPED = tuple(LAWS)  # the package's own laws, registered before any plugin
_NAME = re.compile(r"[a-z][a-z0-9_]*")


class PluginError(ValueError):
    """A plugin that cannot be loaded or declares a law wrongly (one line, the spec named)."""


@dataclasses.dataclass(frozen=True)
class Plugin:
    """One loaded plugin module and the laws it declared."""

    spec: str  # as the scenario wrote it (a path made absolute)
    module: str  # the module's name in sys.modules
    file: str  # its source file
    version: str | None
    sha256: str  # of the source file's bytes
    laws: tuple[str, ...]

    def record(self) -> dict[str, Any]:
        """What a manifest keeps of it (JSON)."""
        return dataclasses.asdict(self) | {"laws": list(self.laws)}


_BY_SPEC: dict[str, tuple[Plugin, list[ControlLaw]]] = {}  # spec (absolute for paths) -> plugin, laws
_BY_LAW: dict[str, Plugin] = {}  # law name -> the plugin that declared it


def is_path(spec: str) -> bool:
    """A spec naming a file (``lqr.py``, ``./laws/lqr.py``) rather than a module."""
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def canonical(spec: str) -> str:
    """The spec as recorded: a file path made absolute, a module or entry-point name as given."""
    return str(Path(spec).expanduser().resolve()) if is_path(spec) else spec


def _entry_point(name: str):
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    return found[0] if found else None


def _import(spec: str):
    """(module, version from an entry point's distribution or None)."""
    if is_path(spec):
        path = Path(spec)
        if not path.is_file():
            raise PluginError(f"plugin {spec!r}: no such file; allowed: a .py file or an importable module")
        digest = hashlib.sha256(str(path).encode()).hexdigest()[:8]
        name = f"mfsmc_jax_plugin_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{digest}"
        if name in sys.modules:
            return sys.modules[name], None
        loader_spec = importlib.util.spec_from_file_location(name, path)
        if loader_spec is None or loader_spec.loader is None:
            raise PluginError(f"plugin {spec!r}: cannot load it as a Python module")
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[name] = module
        try:
            loader_spec.loader.exec_module(module)
        except Exception as e:
            del sys.modules[name]
            raise PluginError(f"plugin {spec!r}: importing it failed ({type(e).__name__}: {e})") from None
        return module, None
    ep = _entry_point(spec)
    target = ep.value.split(":")[0].strip() if ep is not None else spec
    try:
        module = importlib.import_module(target)
    except Exception as e:
        where = f" (entry point {spec!r} of {ENTRY_POINT_GROUP})" if ep is not None else ""
        raise PluginError(
            f"plugin {spec!r}: cannot import module {target!r}{where} ({type(e).__name__}: {e}); allowed: "
            f"a module on the Python path, a .py file, or an entry point of {ENTRY_POINT_GROUP}"
        ) from None
    version = ep.dist.version if ep is not None and ep.dist is not None else None
    return module, version


def _check_law(spec: str, law: Any) -> ControlLaw:
    """The law normalised (its gain group first), or PluginError naming what is wrong."""
    where = f"plugin {spec!r}"
    if not isinstance(law, ControlLaw):
        raise PluginError(f"{where}: LAWS holds a {type(law).__name__}; allowed: ControlLaw values")
    name = law.name
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise PluginError(f"{where}: law name {name!r}; allowed: lower-case letters, digits and _")
    if name in SHIPPED:
        raise PluginError(f"{where}: law {name!r} is a shipped law's name; allowed: a new name")
    gains = law.gains
    fields = getattr(gains, "_fields", None)
    if not isinstance(gains, type) or fields is None:
        raise PluginError(f"{where}: law {name!r} has no gains NamedTuple (ControlLaw.gains)")
    defaults = getattr(gains, "_field_defaults", {})
    for f in fields:
        v = defaults.get(f)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise PluginError(f"{where}: gain {name}.{f} needs a finite float default (has {v!r})")
    limits = dict(law.limits or {})
    import fnmatch

    for pattern, interval in limits.items():
        if not isinstance(interval, Interval):
            raise PluginError(f"{where}: limits[{pattern!r}] of {name!r} is not an Interval")
        if not any(fnmatch.fnmatchcase(f, pattern) for f in fields):
            raise PluginError(
                f"{where}: limits[{pattern!r}] of {name!r} matches no gain ({', '.join(fields)})"
            )
    for f in fields:
        lim = next((i for p, i in limits.items() if fnmatch.fnmatchcase(f, p)), None)
        if lim is not None and not lim.contains(float(defaults[f])):
            raise PluginError(f"{where}: default {name}.{f} = {defaults[f]!r} is not {lim.describe()}")
    own = f"laws.{name}"
    groups = (own,) + tuple(g for g in law.groups if g != own)
    return law._replace(groups=groups, limits=limits)


def _source_hash(module: Any) -> tuple[str, str]:
    file = getattr(module, "__file__", None)
    if not file:
        raise PluginError(f"plugin module {module.__name__!r} has no source file to record")
    return str(Path(file).resolve()), hashlib.sha256(Path(file).read_bytes()).hexdigest()


def load(spec: str) -> Plugin:
    """Import the plugin ``spec`` (once per process) and register its laws."""
    if not isinstance(spec, str) or not spec:
        raise PluginError(f"plugin {spec!r}: allowed: a module name, a .py file or an entry-point name")
    key = canonical(spec)
    if key in _BY_SPEC:
        plugin, laws = _BY_SPEC[key]
        _register(plugin, laws)  # the latest scenario's spec names the law (one file, two specs)
        return plugin
    module, version = _import(key)
    declared = getattr(module, "LAWS", None)
    if declared is None and isinstance(getattr(module, "LAW", None), ControlLaw):
        declared = (module.LAW,)
    if not isinstance(declared, Sequence) or isinstance(declared, str) or not declared:
        raise PluginError(
            f"plugin {spec!r}: declares no laws; allowed: a module with LAWS = (ControlLaw(...), ...)"
        )
    laws = [_check_law(spec, law) for law in declared]
    file, sha = _source_hash(module)
    for law in laws:
        other = _BY_LAW.get(law.name)
        if other is not None and other.file != file:
            raise PluginError(
                f"plugin {spec!r}: law {law.name!r} is already declared by plugin {other.spec!r}"
            )
    version = version or getattr(module, "__version__", None)
    plugin = Plugin(
        key,
        module.__name__,
        file,
        None if version is None else str(version),
        sha,
        tuple(law.name for law in laws),
    )
    _register(plugin, laws)
    _BY_SPEC[key] = (plugin, laws)
    return plugin


def _register(plugin: Plugin, laws: Sequence[ControlLaw]) -> None:
    for law in laws:
        LAWS[law.name] = law
        for pattern, interval in law.limits.items():
            LAW_LIMITS[f"laws.{law.name}.{pattern}"] = interval
        _BY_LAW[law.name] = plugin


def forget_all() -> None:
    """Unregister every plugin law (tests: a process that goes on with the shipped laws only;
    the modules stay imported)."""
    for name in list(_BY_LAW):
        LAWS.pop(name, None)
        for key in [k for k in LAW_LIMITS if k.startswith(f"laws.{name}.")]:
            del LAW_LIMITS[key]
    _BY_LAW.clear()
    _BY_SPEC.clear()


def load_all(specs: Sequence[str]) -> list[Plugin]:
    """:func:`load` each spec, in order."""
    return [load(s) for s in specs]


def gains_record(law: ControlLaw, values: Mapping[str, float] | None = None) -> Any:
    """The law's gains as a package-made record (defaults, then ``values``), floats."""
    merged = {**law.gains._field_defaults, **(values or {})}
    fields = tuple(law.gains._fields)
    return record(f"{law.name}_gains", fields, tuple(float(merged[f]) for f in fields))


def laws_record(names: Sequence[str], current: Any = ()) -> Any:
    """``params.laws`` for the plugin laws ``names`` (in order): each law's record from
    ``current`` where it has one, else its defaults. Empty names: ``()``."""
    if not names:
        return ()
    have: dict[str, Any] = dict(zip(getattr(current, "_fields", ()), current))
    values = tuple(have.get(n, gains_record(LAWS[n])) for n in names)
    return record("laws", tuple(names), values)


def plugin_of(law: str) -> Plugin | None:
    """The plugin that declared ``law`` (None for a shipped law)."""
    return _BY_LAW.get(law)


def provenance(params: Any) -> list[dict[str, Any]]:
    """The plugins whose laws ``params.laws`` holds, as manifests record them (empty without)."""
    seen: dict[str, Plugin] = {}
    for name in getattr(params.laws, "_fields", ()):
        plugin = _BY_LAW.get(name)
        if plugin is not None:
            seen.setdefault(plugin.spec, plugin)
    return [p.record() for p in seen.values()]


def manifest_entry(params: Any) -> dict[str, Any]:
    """``{"plugins": provenance(params)}`` where the scenario loads plugins, else ``{}`` (a
    manifest without plugins keeps the previous release's layout)."""
    return {"plugins": provenance(params)} if params.laws != () else {}


def provenance_changes(old: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]) -> list[str]:
    """What differs between two :func:`provenance` lists, ``"law 'x' (spec): what"`` items."""
    was = {p["spec"]: p for p in old}
    now = {p["spec"]: p for p in new}
    changes = []
    for spec in sorted(set(was) | set(now)):
        a, b = was.get(spec), now.get(spec)
        if a is None or b is None:
            changes.append(f"plugin {spec!r} {'added' if a is None else 'no longer loaded'}")
            continue
        for key in ("sha256", "version", "laws"):
            if a.get(key) != b.get(key):
                short = (lambda v: v[:12]) if key == "sha256" else (lambda v: v)
                changes.append(f"plugin {spec!r} {key} {short(a.get(key))} -> {short(b.get(key))}")
    return changes
