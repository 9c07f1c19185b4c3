"""The package layout (docs/architecture.md "Python"): imports only point down the floors, there is no import
cycle, the light floors import no heavy dependency, and ``dexwarp``'s subcommand list matches the tool modules."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import dexwarp_rs

PACKAGE = "dexwarp_rs"
PACKAGE_DIR = Path(dexwarp_rs.__file__).resolve().parent

# Floors, bottom up: a module may import from its own floor or below. fidelity and learn share floor 2 and
# do not import each other. The root package (which re-exports _native) and _native are below everything.
# The top floor is the command: cli and the command modules that join fidelity and learn (render_cmd, the
# `dexwarp render` command, and render_policy, its --checkpoint half).
FLOORS = {
    "_native": -1,
    "": -1,
    "core": 0,
    "data": 1,
    "fidelity": 2,
    "learn": 2,
    "cli": 3,
    "render_cmd": 3,
    "render_policy": 3,
}
SIBLINGS_APART = {("fidelity", "learn"), ("learn", "fidelity")}

# Heavy third-party modules and the only subpackages (or modules) that may import them at module level;
# everywhere else they are imported inside the functions that need them.
HEAVY = {
    "torch": ("learn",),
    "gymnasium": ("learn.gym_env",),
    "mujoco": ("fidelity",),
    "matplotlib": (),
    "trimesh": (),
    "coacd": (),
}
# What `import dexwarp_rs` and the numpy floors must not pull in.
FORBIDDEN_LIGHT = ("torch", "mujoco", "matplotlib", "gymnasium", "trimesh", "coacd")


def _modules() -> dict[str, Path]:
    """Every Python module of the package (dotted name → file), package data (assets/) excluded."""
    out = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = path.relative_to(PACKAGE_DIR)
        if rel.parts[0] == "assets":
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join([PACKAGE, *parts])] = path
    return out


MODULES = _modules()
KNOWN = set(MODULES) | {f"{PACKAGE}._native"}


def _group(module: str) -> str:
    """The floor key of a module: its subpackage (core, data, fidelity, learn), "cli", "_native" or "" (root)."""
    parts = module.split(".")[1:]
    return parts[0] if parts else ""


def floor(module: str) -> int:
    return FLOORS[_group(module)]


def _is_package(module: str) -> bool:
    return MODULES.get(module, Path()).name == "__init__.py"


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The package modules an import statement of ``module`` imports (``from a import b``: ``a.b`` when that
    is a module, else ``a``)."""
    if isinstance(node, ast.Import):
        targets = [alias.name for alias in node.names]
    else:
        if node.level:
            base = module.split(".") if _is_package(module) else module.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            origin = ".".join(base + ([node.module] if node.module else []))
        else:
            origin = node.module or ""
        targets = [f"{origin}.{alias.name}" if f"{origin}.{alias.name}" in KNOWN else origin for alias in node.names]
    out = []
    for target in targets:
        if target != PACKAGE and not target.startswith(PACKAGE + "."):
            continue
        while target not in KNOWN and "." in target:  # `import dexwarp_rs.core.engine.x` → the module
            target = target.rsplit(".", 1)[0]
        out.append(target)
    return out


def _imports() -> list[tuple[str, str, int, bool]]:
    """(importer, imported package module, line, whether the import is at module level) for every import."""
    edges = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        top = {id(n) for n in tree.body}
        top |= {id(n) for stmt in tree.body if isinstance(stmt, (ast.If, ast.Try)) for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _resolve(module, node):
                    edges.append((module, target, node.lineno, id(node) in top))
    return edges


def _third_party_imports() -> list[tuple[str, str, int]]:
    """(importer, top-level third-party name, line) of every module-level import."""
    out = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        stmts = list(tree.body) + [n for s in tree.body if isinstance(s, (ast.If, ast.Try)) for n in ast.walk(s)]
        for node in stmts:
            if isinstance(node, ast.Import):
                out += [(module, a.name.split(".")[0], node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                out.append((module, node.module.split(".")[0], node.lineno))
    return out


def test_every_module_has_a_floor():
    assert {_group(m) for m in MODULES} <= set(FLOORS), sorted(MODULES)
    for sub in ("core", "data", "fidelity", "learn"):
        assert f"{PACKAGE}.{sub}" in MODULES, f"{sub}/__init__.py is missing"


def test_imports_point_down_the_floors():
    bad = []
    for src, dst, line, _ in _imports():
        if floor(dst) > floor(src) or (_group(src), _group(dst)) in SIBLINGS_APART:
            bad.append(f"{src}:{line} imports {dst} (floor {_group(src) or 'root'} → {_group(dst) or 'root'})")
    assert not bad, "upward or sideways imports:\n" + "\n".join(bad)


def test_package_modules_are_imported_at_module_level():
    """A function-local import of a package module hides a cycle or an upward import: none is allowed."""
    local = [f"{src}:{line} imports {dst} inside a function" for src, dst, line, top in _imports() if not top]
    assert not local, "\n".join(local)


def test_there_is_no_import_cycle():
    graph: dict[str, set[str]] = {m: set() for m in KNOWN}
    for src, dst, _, _ in _imports():
        if dst != src:
            graph[src].add(dst)
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n]
                pytest.fail("import cycle: " + " → ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_heavy_dependencies_are_imported_only_where_they_belong():
    bad = []
    for module, name, line in _third_party_imports():
        if name not in HEAVY:
            continue
        rel = module[len(PACKAGE) + 1 :]
        if not any(rel == allowed or rel.startswith(allowed + ".") for allowed in HEAVY[name]):
            bad.append(f"{module}:{line} imports {name} at module level")
    assert not bad, "\n".join(bad)


def test_the_light_floors_do_not_import_heavy_dependencies():
    light = [
        PACKAGE,
        f"{PACKAGE}.cli",
        f"{PACKAGE}.fidelity",
        f"{PACKAGE}.learn",
        f"{PACKAGE}.fidelity.replay",
        f"{PACKAGE}.fidelity.grasp_stats",
    ]
    light += [m for m in MODULES if _group(m) in ("core", "data")]
    code = (
        f"import importlib, json, sys\nfor m in {light!r}: importlib.import_module(m)\n"
        "import dexwarp_rs.cli\ndexwarp_rs.cli.build_parser()\n"
        f"print(json.dumps([m for m in {list(FORBIDDEN_LIGHT)!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []


def _choices_help(parser) -> dict[str, str]:
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return {a.dest: a.help for a in action._choices_actions}


def test_every_subcommand_is_listed_with_its_modules_help():
    from dexwarp_rs import cli

    listed = _choices_help(cli.build_parser())
    assert list(listed) == [name for name, _, _ in cli.COMMANDS]
    for name, module, help_text in cli.COMMANDS:
        assert importlib.util.find_spec(module) is not None, module
        full = cli.build_parser(name)
        assert full._subparsers is not None
        assert _choices_help(full)[name] == help_text, f"cli.COMMANDS' help of {name!r} is not {module}'s"
        assert list(_choices_help(full)) == list(listed), "the subcommands keep their order"
    assert cli.command_of(["--version"]) is None and cli.command_of(["train", "--help"]) == "train"
    assert cli.command_of(["bogus"]) is None
