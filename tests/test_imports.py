"""No import cycles in src/jamstress: the graph of every import statement, top-level and inside functions.

``from P import name`` is an edge to the module P.name when that is a module of the package, else to
P (a package's ``__init__``). Importing P.m also runs P's ``__init__`` first; that implicit edge is
not counted (it would make every module depend on jamstress/__init__.py). Backend modules are
loaded by name (``jamstress.backends.load``), which is not an import statement: they sit above
``simulation`` and ``protocols`` and may import them.
"""

import ast
from pathlib import Path

import jamstress

PACKAGE = Path(jamstress.__file__).parent


def source_modules() -> dict:
    """{dotted name: (path, is a package)} for every module under src/jamstress."""
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        package = parts[-1] == "__init__"
        modules[".".join(parts[:-1] if package else parts)] = (path, package)
    return modules


def import_target(node: ast.ImportFrom, here: str) -> str:
    """The module a ``from … import`` statement in package ``here`` names (relative levels resolved)."""
    if node.level:
        base = here.split(".")[:len(here.split(".")) - node.level + 1]
        return ".".join(base + ([node.module] if node.module else []))
    return node.module or ""


def jamstress_imports(tree, here: str):
    """(target module, alias) of every ``from jamstress… import`` name in ``tree``; (name, None) for ``import``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = import_target(node, here)
            if target.split(".")[0] == "jamstress":
                yield from ((target, alias) for alias in node.names)
        elif isinstance(node, ast.Import):
            yield from ((a.name, None) for a in node.names if a.name.split(".")[0] == "jamstress")


def import_graph() -> dict:
    """{module: set of jamstress modules it imports} for every module under src/jamstress."""
    modules = source_modules()
    graph = {}
    for name, (path, package) in modules.items():
        here = name if package else name.rsplit(".", 1)[0]
        edges = set()
        for target, alias in jamstress_imports(ast.parse(path.read_text(), str(path)), here):
            sub = target if alias is None else f"{target}.{alias.name}"
            edges.add(sub if sub in modules else target)
        edges.discard(name)
        graph[name] = edges
    return graph


def cycles(graph: dict) -> list:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_parser_sees_top_level_and_in_function_imports():
    graph = import_graph()
    assert "jamstress.stress._geometry" in graph["jamstress.stress._spectra"]  # top level
    assert "jamstress.h5" in graph["jamstress.io.commands"]  # inside export_lammps
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def _private_uses(path: Path, here: str, modules: dict) -> list[str]:
    """``from M import _name`` and ``alias._name`` (alias an imported jamstress module) in one source file, where
    M lies outside the file's own package: (name, M) for each."""
    tree = ast.parse(path.read_text(), str(path))
    found, aliases = [], {}
    for target, alias in jamstress_imports(tree, here):
        if alias is None:
            continue  # ``import jamstress.x`` binds the top-level name only
        sub = f"{target}.{alias.name}"
        if sub in modules:
            aliases[alias.asname or alias.name] = sub
        elif alias.name.startswith("_") and not alias.name.startswith("__"):
            found.append((alias.name, target))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            found.append((node.attr, aliases[node.value.id]))
    # a private name is private to its module, or to its subpackage (jamstress.stress, jamstress.io.lammps, …),
    # whose modules may share it; the top-level package is no such scope
    packages = {name for name, (_, package) in modules.items() if package}

    def scope(target):
        return target if target in packages else target.rsplit(".", 1)[0]

    return [f"{name} from {target}" for name, target in found
            if scope(target) == "jamstress" or not (here + ".").startswith(scope(target) + ".")]


def test_no_module_uses_a_private_name_of_another_package():
    """``_private`` names (not modules) cross no package boundary: ``from jamstress.analysis import _x`` in
    jamstress.ensemble fails, ``from .dump import _parse`` inside jamstress.io.lammps does not. Tests may."""
    modules = source_modules()
    bad = {}
    for name, (path, package) in modules.items():
        here = name if package else name.rsplit(".", 1)[0]
        uses = _private_uses(path, here, modules)
        if uses:
            bad[name] = uses
    assert bad == {}
