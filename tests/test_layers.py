"""How the packages stand on each other, read from their import statements (no import is
executed): ``common`` is the ground floor and imports none of the others; ``geometry``
imports neither model; ``fullmodel`` does not import ``thinlayer`` (nor ``comparison``,
except its deprecated ``python -m fullmodel.report`` shim); ``thinlayer`` imports neither
``geometry`` nor ``fullmodel``; and the modules of ``geometry`` import each other without
a cycle."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("common", "geometry", "thinlayer", "fullmodel", "comparison")
FORBIDDEN = {
    "common": {"geometry", "thinlayer", "fullmodel", "comparison"},
    "geometry": {"thinlayer", "fullmodel", "comparison"},
    "thinlayer": {"geometry", "fullmodel", "comparison"},
    "fullmodel": {"thinlayer", "comparison"},
    "comparison": set(),
}
# The old command line forwards to its new home (see the module's docstring).
EXEMPT = {("fullmodel/report/__main__.py", "comparison")}


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: pathlib.Path) -> set[str]:
    """Absolute names of every module ``path`` imports, anywhere in the file."""
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # `from pkg import module`
    return out


def _files(pkg):
    return sorted((ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("pkg", PACKAGES)
def test_packages_import_only_what_stands_below_them(pkg):
    bad = []
    for path in _files(pkg):
        rel = str(path.relative_to(ROOT))
        for mod in imported_modules(path):
            top = mod.split(".")[0]
            if top in FORBIDDEN[pkg] and (rel, top) not in EXEMPT:
                bad.append(f"{rel} imports {mod}")
    assert not bad, "\n".join(sorted(set(bad)))


def test_geometry_has_no_import_cycle():
    modules = {_module_name(p): p for p in _files("geometry")}
    graph = {m: {d for d in imported_modules(p) if d in modules and d != m
                 and d != "geometry"} for m, p in modules.items()}

    def visit(m, stack):
        assert m not in stack, "import cycle: " + " -> ".join([*stack, m])
        for d in graph[m]:
            visit(d, [*stack, m])

    for m in graph:
        visit(m, [])
