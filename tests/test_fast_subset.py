"""The fast subset (``pytest -m "not slow"``) still reaches every module.

Tests that take long are marked ``@pytest.mark.slow`` (registered in
``pyproject.toml``); the README's quick command leaves them out, CI runs them
all. This test keeps the quick command honest: every module of ``whsim`` and
``policies`` must be imported by code that the fast subset runs.

The check reads the sources (``ast``), so it costs milliseconds and needs no
coverage tool:

* Roots: what non-slow test code names: its imports (the module-level ones of
  a test file with at least one non-slow test, those inside its non-slow
  tests, fixtures and helpers), a string that is a module's name (an
  ``importlib.import_module`` argument), ``-m PACKAGE`` (a subprocess that
  runs ``PACKAGE.__main__``) and a name in a string registry (a policy or
  experiment name: see :func:`registries`). ``conftest.py`` and the helper modules that
  such code imports (``tests/floors.py``) count as well.
* Closure: a module imports what its module-level code imports (outside
  ``if TYPE_CHECKING:`` and function bodies), and a module imports its
  parent packages; imports inside functions are not followed, since they may
  never run.

A module that only slow tests reach fails the test, by name: import it in a
fast test that exercises it, or unmark one of its tests. A module that no
test at all reaches is a gap of the suite, not of the marks: it is named in
a warning.
"""

from __future__ import annotations

import ast
import functools
import itertools
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("whsim", "policies")
TESTS = ROOT / "tests"


# ------------------------------------------------------------- the modules
@functools.cache
def _parse(path: Path) -> ast.Module:
    """A source file's tree, read once per session (the checks walk each file several times)."""
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def package_modules() -> dict[str, Path]:
    """Dotted name -> source file of every module of the packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_time_nodes(body: list[ast.stmt]) -> Iterator[ast.AST]:
    """The nodes that run when a module is imported (not functions, not TYPE_CHECKING)."""
    for stmt in body:
        if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef):
            # Decorators and defaults run at import; the body does not.
            yield from stmt.decorator_list
            continue
        if isinstance(stmt, ast.If) and _is_type_checking(stmt.test):
            yield from _import_time_nodes(stmt.orelse)
            continue
        if isinstance(stmt, ast.ClassDef):
            yield from stmt.decorator_list
            yield from _import_time_nodes(stmt.body)
            continue
        nested = [getattr(stmt, name, None) for name in ("body", "orelse", "finalbody")]
        handlers = getattr(stmt, "handlers", [])
        if any(isinstance(b, list) for b in nested) or handlers:
            # if / try / with / for at module level: their headers and bodies run.
            for name, value in ast.iter_fields(stmt):
                if name in ("body", "orelse", "finalbody"):
                    yield from _import_time_nodes(value)
                elif name == "handlers":
                    for h in value:
                        yield from _import_time_nodes(h.body)
                elif isinstance(value, ast.AST):
                    yield value
            continue
        yield stmt


def _imports(nodes: Iterator[ast.AST] | list[ast.AST], module: str, is_package: bool) -> set[str]:
    """Dotted names that the import statements among ``nodes`` (and their children) load."""
    names: set[str] = set()
    for top in nodes:
        for node in ast.walk(top):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, module, is_package)
                if base:
                    names.add(base)
                    names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    parts = module.split(".")
    keep = len(parts) - node.level + (1 if is_package else 0)
    base = parts[:keep]
    return ".".join(base + ([node.module] if node.module else []))


def _with_parents(names: set[str]) -> set[str]:
    out = set()
    for name in names:
        parts = name.split(".")
        out.update(".".join(parts[:k]) for k in range(1, len(parts) + 1))
    return out


def registries(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Names that a string registry maps to a module (``"asnas": "policies.dispatch.asnas:X"``).

    Any dict literal of the packages whose keys are strings and whose values
    all name a package module (``module`` or ``module:attr``) is a registry:
    the policy registry and ``EXPERIMENTS`` are, so a fast test that runs
    ``"random"`` or ``"nav-sensor-q"`` reaches that module.
    """
    names: dict[str, set[str]] = {}
    for path in modules.values():
        for node in ast.walk(_parse(path)):
            if not isinstance(node, ast.Dict) or not node.keys:
                continue
            pairs = list(zip(node.keys, node.values, strict=True))
            if not all(
                isinstance(k, ast.Constant)
                and isinstance(k.value, str)
                and isinstance(v, ast.Constant)
                and isinstance(v.value, str)
                and v.value.partition(":")[0] in modules
                for k, v in pairs
            ):
                continue
            for k, v in pairs:
                names.setdefault(k.value, set()).add(v.value.partition(":")[0])
    return names


# ------------------------------------------------------------ the test side
def _is_slow_mark(node: ast.expr, aliases: set[str]) -> bool:
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Name):
        return node.id in aliases
    return isinstance(node, ast.Attribute) and node.attr == "slow"


def _slow_aliases(tree: ast.Module) -> set[str]:
    """Module-level names bound to ``pytest.mark.slow`` (``slow = pytest.mark.slow``)."""
    return {
        target.id
        for stmt in tree.body
        if isinstance(stmt, ast.Assign) and _is_slow_mark(stmt.value, set())
        for target in stmt.targets
        if isinstance(target, ast.Name)
    }


def _file_is_slow(tree: ast.Module, aliases: set[str]) -> bool:
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "pytestmark" for t in stmt.targets
        ):
            marks = (
                stmt.value.elts if isinstance(stmt.value, ast.List | ast.Tuple) else [stmt.value]
            )
            if any(_is_slow_mark(m, aliases) for m in marks):
                return True
    return False


@dataclass
class FileNames:
    """What one file under ``tests/`` names, split by whether fast tests run it."""

    module: str
    fast_tests: int = 0
    slow_tests: int = 0
    fast_names: set[str] = field(default_factory=set)
    strings: set[str] = field(default_factory=set)


def _strings(nodes: list[ast.AST]) -> set[str]:
    found = set()
    for top in nodes:
        for node in ast.walk(top):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                found.add(node.value)
            elif isinstance(node, ast.List | ast.Tuple):  # "-m", "whsim.cli"
                items = [e.value for e in node.elts if isinstance(e, ast.Constant)]
                found.update(f"{b}.__main__" for a, b in itertools.pairwise(items) if a == "-m")
    return found


def read_test_file(path: Path, base: Path = TESTS, *, marks: bool = True) -> FileNames:
    """The names that the fast tests of ``path`` (a file under ``base``) can load.

    With ``marks=False`` every test counts as fast (what the full suite loads).
    """
    rel = path.relative_to(base).with_suffix("")
    module = ".".join(rel.parts)
    tree = _parse(path)
    aliases = _slow_aliases(tree) | {"slow"}
    whole_file_slow = marks and _file_is_slow(tree, aliases)
    if not marks:
        aliases = set()
    info = FileNames(module)
    fast_code: list[ast.AST] = []
    support: list[ast.AST] = []  # module level, fixtures and helpers: run if any fast test runs

    def visit(body: list[ast.stmt], slow: bool, in_class: bool) -> None:
        for stmt in body:
            if isinstance(stmt, ast.ClassDef):
                marked = marks and any(_is_slow_mark(d, aliases) for d in stmt.decorator_list)
                cls_slow = slow or marked
                visit(stmt.body, cls_slow, True)
            elif isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef):
                if stmt.name.startswith("test"):
                    marked = marks and any(_is_slow_mark(d, aliases) for d in stmt.decorator_list)
                    fn_slow = slow or marked
                    if fn_slow:
                        info.slow_tests += 1
                    else:
                        info.fast_tests += 1
                        fast_code.append(stmt)
                else:
                    support.append(stmt)
            elif not in_class:
                support.append(stmt)

    visit(tree.body, whole_file_slow, False)
    if path.name == "conftest.py" or not path.name.startswith("test_"):
        # conftest runs in every session; a helper module runs when a fast test imports it.
        fast_code += support
    elif info.fast_tests:
        fast_code += support
    info.fast_names = _imports(fast_code, module, is_package=False)
    info.strings = _strings(fast_code)
    return info


def fast_reach(*, marks: bool = True) -> tuple[set[str], dict[str, Path]]:
    """The package modules that the fast subset imports, and all of them.

    With ``marks=False``: those that the whole suite imports.
    """
    modules = package_modules()
    registry = registries(modules)
    tests = {p: read_test_file(p, marks=marks) for p in sorted(TESTS.rglob("*.py"))}
    helpers = {t.module: t for p, t in tests.items() if not p.name.startswith("test_")}
    names: set[str] = set()
    seen_helpers: set[str] = set()
    todo = [t for p, t in tests.items() if p.name.startswith("test_") or p.name == "conftest.py"]
    while todo:
        t = todo.pop()
        names |= t.fast_names | {s for s in t.strings if s in modules}
        names.update(m for s in t.strings for m in registry.get(s, ()))
        for name in t.fast_names:
            if name in helpers and name not in seen_helpers:
                seen_helpers.add(name)
                todo.append(helpers[name])
    reached: set[str] = set()
    todo_mods = [n for n in _with_parents(names) if n in modules]
    while todo_mods:
        name = todo_mods.pop()
        if name in reached:
            continue
        reached.add(name)
        path = modules[name]
        tree = _parse(path)
        at_import = list(_import_time_nodes(tree.body))
        loads = _imports(at_import, name, path.name == "__init__.py")
        # A class attribute naming a registered policy (ddqn's ``navigator = "park"``).
        loads.update(m for text in _strings(at_import) for m in registry.get(text, ()))
        todo_mods += [n for n in _with_parents(loads) if n in modules and n not in reached]
    return reached, modules


REACHED_INDIRECTLY = {
    "whsim.orders": (
        "test_scenario.py",
        "loads the shipped orders-from-csv scenario, whose demand.source "
        "whsim.scenario reads through whsim.orders (a function-level import)",
    ),
}
"""Modules that fast tests exercise through a function-level import: the
test file (it must hold fast tests) and how. Prefer a direct import in a
fast test to an entry here."""


# -------------------------------------------------------------------- tests
def test_every_module_is_imported_by_the_fast_subset() -> None:
    reached, modules = fast_reach()
    for module, (test_file, _how) in REACHED_INDIRECTLY.items():
        assert read_test_file(TESTS / test_file).fast_tests, f"{module}: {test_file} is all slow"
    by_suite, _ = fast_reach(marks=False)
    untested = sorted(set(modules) - by_suite - set(REACHED_INDIRECTLY))
    if untested:
        # No test at all imports these: a gap of the suite, not of the slow
        # marks, so it is said (in the warnings summary) and does not fail here.
        warnings.warn(
            f"no test imports {', '.join(untested)}: add a fast test for each", stacklevel=1
        )
    missing = sorted(set(modules) - reached - set(REACHED_INDIRECTLY) - set(untested))
    assert not missing, (
        f"{len(missing)} module(s) that only slow tests import: {', '.join(missing)}; "
        "import each in a fast test that exercises it, or unmark one of its tests"
    )


def test_the_slow_marks_are_seen(tmp_path: Path) -> None:
    """The reader tells a slow test from a fast one, however the mark is written."""
    src = """
import pytest
from whsim import layout
slow = pytest.mark.slow

@pytest.mark.slow
def test_a():
    import whsim.engine

@slow
def test_b():
    import whsim.sweep

def test_c():
    from whsim.report import render
    run(["python", "-m", "whsim.cli"])

@pytest.mark.slow
class TestD:
    def test_e(self):
        import whsim.bounds
"""
    path = tmp_path / "test_probe.py"
    path.write_text(src, encoding="utf-8")
    info = read_test_file(path, tmp_path)
    assert (info.fast_tests, info.slow_tests) == (1, 3)
    assert {"whsim", "whsim.layout", "whsim.report", "whsim.report.render"} <= info.fast_names
    assert not {"whsim.engine", "whsim.sweep", "whsim.bounds"} & info.fast_names
    assert "whsim.cli.__main__" in info.strings
    whole = ast.parse("import pytest\npytestmark = [pytest.mark.slow]\n")
    assert _file_is_slow(whole, set())
