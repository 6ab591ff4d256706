"""The import contract of docs/design.md: which layer may import which.

- core (``gridnav.*`` except ``gridnav.app`` and ``gridnav.experiments``) imports none of
  physics, viz, gridnav.app, gridnav.experiments, pymunk, rerun, cv2, av;
- ``physics`` imports only the core (and pymunk);
- ``viz`` imports the core and physics;
- ``gridnav.experiments`` never imports ``gridnav.app``.

:func:`layer_violations` reads every module's AST (imports inside functions included, relative
imports resolved, ``importlib.import_module("...")`` / ``__import__("...")`` with a literal name
too), so it holds for deferred imports that load-time checks never see. The same rules are
``[tool.importlinter]`` contracts in pyproject.toml, run here through ``lint-imports``.

Inside the core, no function imports one of the core's own modules (:func:`deferred_imports`;
third-party imports may be deferred), and the core's import graph has no cycle
(:func:`import_cycles`); no function is over 80 lines (:func:`long_functions`). Each check is
shown to catch a planted case.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gridnav", "physics", "viz")
_NOT_CORE = ("gridnav.app", "gridnav.experiments")
FORBIDDEN = {
    "core": ("physics", "viz", "gridnav.app", "gridnav.experiments", "pymunk", "rerun", "cv2", "av"),
    "physics": ("viz", "gridnav.app", "gridnav.experiments", "rerun", "cv2", "av"),
    "viz": ("gridnav.app", "gridnav.experiments"),
    "experiments": ("gridnav.app",),
    "app": (),
}
"""Layer -> the module prefixes it must not import."""


@dataclass(frozen=True)
class Violation:
    path: str
    """The file, relative to the source root (POSIX separators)."""
    line: int
    module: str
    """The importing module."""
    imported: str
    """The forbidden module it names."""

    def __str__(self):
        return f"{self.path}:{self.line}: {self.module} imports {self.imported}"


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def layer_of(module: str) -> str:
    """core, physics, viz, experiments or app."""
    if _within(module, "gridnav.app"):
        return "app"
    if _within(module, "gridnav.experiments"):
        return "experiments"
    return "core" if _within(module, "gridnav") else module.split(".")[0]


def _module_name(root: Path, path: Path) -> tuple[str, bool]:
    """(dotted module name, is a package __init__) of a source file under ``root``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts.pop()
    return ".".join(parts), is_pkg


def imported_names(tree: ast.AST, module: str, is_pkg: bool):
    """(line, absolute module name) for every import anywhere in ``tree``. ``from a import b``
    yields ``a`` and ``a.b`` (b may be a submodule); relative imports are resolved against
    ``module``."""
    package = module.split(".") if is_pkg else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)] if node.level > 1 else package
                base_name = ".".join(base + ([node.module] if node.module else []))
            else:
                base_name = node.module
            if node.module:
                yield node.lineno, base_name
            for alias in node.names:
                if alias.name != "*":
                    yield node.lineno, f"{base_name}.{alias.name}"
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            fname = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if fname in ("import_module", "__import__"):
                yield node.lineno, node.args[0].value


def layer_violations(root: Path) -> list[Violation]:
    """Every import under ``root``/{gridnav,physics,viz} that breaks the layer rules, sorted."""
    root = Path(root)
    found = set()
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            module, is_pkg = _module_name(root, path)
            forbidden = FORBIDDEN[layer_of(module)]
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for line, name in imported_names(tree, module, is_pkg):
                for prefix in forbidden:
                    if _within(name, prefix):
                        found.add(Violation(path.relative_to(root).as_posix(), line, module, prefix))
    return sorted(found, key=lambda v: (v.path, v.line, v.imported))


def test_the_tree_keeps_its_layers():
    assert [str(v) for v in layer_violations(ROOT)] == []


def test_the_checker_reads_every_package():
    """Guard against a checker that passes because it reads nothing."""
    modules = {_module_name(ROOT, p)[0] for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    assert {"gridnav.evaluate", "gridnav.app.cli", "gridnav.experiments.fidelity", "physics", "viz.record"} <= modules
    assert {layer_of(m) for m in modules} == {"core", "app", "experiments", "physics", "viz"}


def _plant(root: Path, rel: str, text: str) -> int:
    """Append ``text`` to ``root/rel``; returns the line number of its last line."""
    path = root / rel
    source = path.read_text(encoding="utf-8").rstrip("\n") + "\n\n\n" + text.rstrip("\n") + "\n"
    path.write_text(source, encoding="utf-8")
    return source.count("\n")


@pytest.fixture
def tree_copy(tmp_path):
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


PLANTS = [  # file, appended code, the importing module, what it names
    ("gridnav/world.py", "def _planted():\n    import viz\n", "gridnav.world", "viz"),
    ("gridnav/sensors.py", "def _planted():\n    from .app import cli\n", "gridnav.sensors", "gridnav.app"),
    ("gridnav/features.py", "def _planted():\n    import importlib\n    return importlib.import_module('physics')\n",
     "gridnav.features", "physics"),
    ("physics/config.py", "from gridnav.app import cli\n", "physics.config", "gridnav.app"),
    ("gridnav/experiments/eda.py", "def _planted():\n    from ..app import reports\n", "gridnav.experiments.eda",
     "gridnav.app"),
    ("viz/record.py", "def _planted():\n    from gridnav import experiments\n", "viz.record", "gridnav.experiments"),
]


def test_planted_upward_imports_are_reported_with_file_and_line(tree_copy):
    assert layer_violations(tree_copy) == []
    expected = [Violation(rel, _plant(tree_copy, rel, code), module, imported) for rel, code, module, imported in PLANTS]
    assert layer_violations(tree_copy) == sorted(expected, key=lambda v: (v.path, v.line, v.imported))


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    script = Path(sys.executable).parent / "lint-imports"
    if not script.exists():
        pytest.skip("import-linter is not installed (pip install -e '.[dev]')")
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(script), "--no-cache", "--config", str(root / "pyproject.toml")], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)


def test_import_linter_contracts_are_kept():
    r = _lint_imports(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 kept, 0 broken" in r.stdout


def test_import_linter_sees_a_planted_import_inside_a_function(tree_copy):
    shutil.copy(ROOT / "pyproject.toml", tree_copy / "pyproject.toml")
    line = _plant(tree_copy, "gridnav/world.py", "def _planted():\n    import viz\n")
    r = _lint_imports(tree_copy)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "gridnav.world -> viz (l.%d)" % line in r.stdout, r.stdout


MAX_FUNCTION_LINES = 80
"""No function of gridnav/, physics/ or viz/ is longer (def to last line, decorators excluded)."""


def long_functions(root: Path) -> list[str]:
    out = []
    for package in ("gridnav", "physics", "viz"):
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        out.append(f"{path.relative_to(root)}:{node.lineno} {node.name} ({lines} lines)")
    return out


def test_no_function_is_over_80_lines(tmp_path):
    assert long_functions(ROOT) == []
    (tmp_path / "gridnav").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "gridnav" / "long.py").write_text("def planted():\n" + body)
    assert long_functions(tmp_path) == [f"gridnav/long.py:1 planted ({MAX_FUNCTION_LINES + 1} lines)"]


# ----------------------------------------------------------------------------- the core's own imports

def _core_modules(root: Path) -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in sorted((root / "gridnav").rglob("*.py")):
        module, is_pkg = _module_name(root, path)
        if layer_of(module) == "core":
            out[module] = (path, is_pkg)
    return out


def _core_imports(root: Path):
    """(module, line, imported core module, inside a function) for every import of a core
    module by a core module; ``from a import b`` counts as importing ``a.b`` when that is a
    module, else ``a``, and importing ``a.b.c`` also imports its package ``a.b`` (unless that
    package holds the importing module, or is the root ``gridnav``, which every import of a
    submodule passes through)."""
    modules = _core_modules(root)
    for module, (path, is_pkg) in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        in_function = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                       for n in ast.walk(f)}
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            names = {name for line, name in imported_names(node, module, is_pkg)}
            targets = {n for n in names if n in modules and n != module}
            targets |= {p for t in targets for p in _parents(t)
                        if p in modules and p != "gridnav" and p != module and not module.startswith(p + ".")}
            for target in sorted(targets):
                yield module, node.lineno, target, id(node) in in_function


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def deferred_imports(root: Path) -> list[str]:
    """Every import of a core module inside a function of the core (it would hide a cycle)."""
    modules = _core_modules(root)
    return sorted({f"{modules[m][0].relative_to(root).as_posix()}:{line}: {m} imports {t}"
                   for m, line, t, deferred in _core_imports(root) if deferred})


def import_cycles(root: Path) -> list[list[str]]:
    """The strongly connected groups (more than one module) of the core's import graph."""
    edges: dict[str, set] = {}
    for m, _, t, _ in _core_imports(root):
        edges.setdefault(m, set()).add(t)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups = []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(_core_modules(root)):
        if v not in index:
            visit(v)
    return sorted(groups)


def test_the_core_defers_no_import_of_its_own_modules():
    assert deferred_imports(ROOT) == []


def test_the_core_has_no_import_cycle():
    assert import_cycles(ROOT) == []
    assert len(list(_core_imports(ROOT))) > 150  # the checker reads the core's imports


def test_a_planted_deferred_import_and_a_planted_cycle_are_reported(tree_copy):
    line = _plant(tree_copy, "gridnav/world.py", "def _planted():\n    from .dataset import preset\n")
    assert deferred_imports(tree_copy) == [f"gridnav/world.py:{line}: gridnav.world imports gridnav.dataset"]
    assert import_cycles(tree_copy) != []  # dataset imports world: the deferred edge closes a cycle
    fresh = tree_copy / "fresh"
    shutil.copytree(tree_copy / "gridnav", fresh / "gridnav")
    (fresh / "gridnav" / "world.py").write_text((ROOT / "gridnav" / "world.py").read_text())
    assert deferred_imports(fresh) == [] and import_cycles(fresh) == []
    _plant(fresh, "gridnav/features.py", "from .evaluate import EvalConfig  # noqa: E402\n")
    cycles = import_cycles(fresh)
    assert any({"gridnav.features", "gridnav.evaluate"} <= set(group) for group in cycles), cycles
