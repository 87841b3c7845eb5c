"""The package's layers: every import points down the layer list of README.md's package layout.

The rule is read from the source, not from a running interpreter: every ``import`` and ``from ...
import`` in every module of ``mfsmc_jax`` (module-level, function-local and ``TYPE_CHECKING``
ones alike) is resolved to the module it names, and that module must sit in the same layer as the
importer or below it. ``mfsmc_jax/__init__.py`` is the public facade and may import anything;
importing the package root itself is allowed only for ``__version__``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "mfsmc_jax"
MAX_LINES = 800

# Bottom to top; a module belongs to the layer of the longest prefix that names it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("names", "params", "runtime", "streams"),
    (
        "flight.trajectory",
        "flight.plant",
        "flight.noise",
        "flight.sensors",
        "flight.estimator",
        "flight.prefilter",
        "flight.metrics",
    ),
    ("controllers",),
    ("flight.closed_loop", "flight"),
    ("analysis",),
    ("config", "vehicles"),
    ("engine",),
    ("plotting",),
    ("outputs",),
    ("report",),
    ("cli",),
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer(module: str) -> int:
    """Index in LAYERS of ``mfsmc_jax.<module>``; -1 for the package root (the facade)."""
    name = module.removeprefix("mfsmc_jax").removeprefix(".")
    if not name:
        return -1
    best, where = -1, None
    for i, members in enumerate(LAYERS):
        for m in members:
            if (name == m or name.startswith(m + ".")) and len(m) > best:
                best, where = len(m), i
    if where is None:
        raise AssertionError(f"mfsmc_jax.{name} is in no layer: add it to LAYERS and README.md")
    return where


def imports(path: Path, known: set[str]) -> list[tuple[int, str, list[str]]]:
    """``(line, imported module, names)`` for every import of a ``mfsmc_jax`` module in ``path``."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name, []) for a in node.names if a.name.split(".")[0] == "mfsmc_jax"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "mfsmc_jax":
                continue
            for a in node.names:  # `from pkg import module` imports that module
                sub = f"{target}.{a.name}"
                found.append((node.lineno, sub if sub in known else target, [a.name]))
    return found


def test_every_module_is_in_a_layer():
    for name in modules():
        layer(name)


def test_every_import_points_down_the_layers():
    mods = modules()
    known = set(mods)
    wrong = []
    for name, path in mods.items():
        if name == "mfsmc_jax":
            continue
        mine = layer(name)
        for line, target, names in imports(path, known):
            theirs = layer(target)
            if theirs == -1:
                if names != ["__version__"]:
                    wrong.append(f"{path.relative_to(ROOT)}:{line} imports the package facade ({names})")
            elif theirs > mine:
                wrong.append(
                    f"{path.relative_to(ROOT)}:{line} ({LAYERS[mine][0]}, layer {mine}) imports "
                    f"{target} (layer {theirs})"
                )
    assert not wrong, "imports that point up:\n" + "\n".join(wrong)


def test_figures_take_data_not_engines():
    """plotting/ sits above engine/ but draws from tables and arrays only: engines return data,
    outputs/ hands it to the figures."""
    mods = modules()
    known = set(mods)
    wrong = [
        f"{path.relative_to(ROOT)}:{line} imports {target}"
        for name, path in mods.items()
        if name.startswith("mfsmc_jax.plotting")
        for line, target, _ in imports(path, known)
        if target.startswith("mfsmc_jax.engine")
    ]
    assert not wrong, "\n".join(wrong)


def test_the_rule_sees_function_local_and_relative_imports(tmp_path):
    """The import reader itself: a function-local import and a relative one are both found."""
    pkg = tmp_path / "mfsmc_jax" / "engine"
    pkg.mkdir(parents=True)
    src = pkg / "x.py"
    src.write_text("def f():\n    from mfsmc_jax.plotting import maps\n\nfrom ..cli import main\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        found = imports(src, {"mfsmc_jax.plotting.maps"})
    finally:
        ROOT = saved
    assert sorted((line, t, n) for line, t, n in found) == [
        (2, "mfsmc_jax.plotting.maps", ["maps"]),
        (4, "mfsmc_jax.cli", ["main"]),
    ]
    assert layer("mfsmc_jax.plotting.maps") > layer("mfsmc_jax.engine.x")


@pytest.mark.parametrize("name", sorted(modules()))
def test_no_module_is_over_the_line_limit(name):
    lines = len(modules()[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{name} has {lines} lines (at most {MAX_LINES}: split it by job)"


def test_the_readme_lists_the_layers_in_this_order():
    """README.md's package layout names each layer's first module, bottom first is top of the
    list there, so the list in the README is the rule this file checks."""
    text = (ROOT / "README.md").read_text()
    layout = text.split("## Package layout", 1)[1].split("\n## ", 1)[0]
    positions = []
    for members in LAYERS:
        stem = members[0].replace(".", "/").split("/")[-1]
        hit = re.search(rf"^\s+{re.escape(stem)}(\.py|/)", layout, re.M)
        assert hit, f"README.md's package layout does not list {members[0]}"
        positions.append(hit.start())
    assert positions == sorted(positions), "README.md lists the layers in another order than LAYERS"
