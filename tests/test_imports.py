"""The package's layering, read from the source (docs/design.md, "Module map"): no import cycles
between cueball's modules, counting every import of one (at module level, inside functions and
under ``if TYPE_CHECKING:``); no module imports another's private names; no module is too long."""

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "cueball"
MAX_LINES = 550


def _name(path: Path) -> str:
    """The dotted module name of a file of the package."""
    parts = ["cueball", *path.relative_to(PACKAGE).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(module: str):
    """Every ``(imported module, names, line)`` of cueball in ``module``'s source, wherever the
    statement is; ``names`` are those of a ``from ... import`` (empty for ``import``)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "cueball" or alias.name.startswith("cueball."):
                    yield alias.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from its package up
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target != "cueball" and not target.startswith("cueball."):
                continue
            names = tuple(a.name for a in node.names)
            if target in MODULES and MODULES[target].name == "__init__.py":
                # ``from cueball import x``: x is a module of the package or a name of it
                subs = [n for n in names if f"{target}.{n}" in MODULES]
                for n in subs:
                    yield f"{target}.{n}", (), node.lineno
                rest = tuple(n for n in names if n not in subs)
                if rest:
                    yield target, rest, node.lineno
            else:
                yield target, names, node.lineno


def _graph() -> dict[str, dict[str, list[int]]]:
    """module -> {imported module -> lines}, cueball's modules only."""
    graph: dict[str, dict[str, list[int]]] = {m: defaultdict(list) for m in MODULES}
    for module in MODULES:
        for target, _, line in _imports(module):
            graph[module][target].append(line)
    return graph


def _cycles(graph) -> list[list[str]]:
    """Every elementary cycle, each once: started at its smallest module, through larger ones."""
    found = []
    for start in sorted(graph):
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(graph[node], reverse=True):
                if nxt == start:
                    found.append(path)
                elif nxt > start and nxt not in path and nxt in graph:
                    stack.append((nxt, [*path, nxt]))
    return sorted(found, key=lambda c: (len(c), c))


def test_every_module_is_found():
    assert {"cueball", "cueball.world", "cueball.render", "cueball.cli"} <= set(MODULES)
    assert all(target in MODULES for m in MODULES for target, _, _ in _imports(m)), \
        "an import names a cueball module that does not exist"


def test_the_modules_import_each_other_without_cycles():
    graph = _graph()
    cycles = _cycles(graph)

    def where(a, b):
        return f"{a} -> {b} (line {', '.join(map(str, graph[a][b]))})"

    text = ["  " + " -> ".join([*c, c[0]]) + "\n      " +
            "; ".join(where(a, b) for a, b in zip(c, [*c[1:], c[0]], strict=True))
            for c in cycles]
    assert not cycles, f"{len(cycles)} import cycle(s):\n" + "\n".join(text)


def test_no_module_imports_another_modules_private_names():
    bad = []
    for module in MODULES:
        for target, names, line in _imports(module):
            if target == module:
                continue
            private = [n for n in names if n.startswith("_") and not
                       (n.startswith("__") and n.endswith("__"))]
            if private or any(p.startswith("_") and not p.startswith("__")
                              for p in target.split(".")):
                bad.append(f"{module} (line {line}): from {target} import "
                           f"{', '.join(private or names)}")
    assert not bad, "private imports:\n  " + "\n  ".join(bad)


def test_every_module_is_at_most_550_lines():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def _design_imports() -> dict[str, set[str]]:
    """docs/design.md's module map: module -> the modules its row says it imports (rows whose
    column is not a plain list, such as "the modules above", left out)."""
    text = (PACKAGE.parents[1] / "docs" / "design.md").read_text()
    table = text.split("## Module map", 1)[1]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("`"):
            continue
        names, listed = cells[0], cells[2]
        if listed.startswith("(") or "above" in listed:
            continue
        deps = set() if listed == "-" else {x.strip() for x in listed.split(",")}
        for name in names.replace("`", "").split(","):
            rows[name.split(" ")[0].strip()] = deps
    return rows


def test_the_design_documents_every_modules_imports():
    """Each module's imports (``progress``, ``overrides`` and the package itself left out, as
    the page says; a package's modules counted together) are those its design.md row lists."""
    graph = _graph()
    left_out = {"cueball", "cueball.progress", "cueball.overrides"}
    wrong = []
    for name, listed in _design_imports().items():
        mods = [m for m in MODULES if m == f"cueball.{name}" or m.startswith(f"cueball.{name}.")]
        assert mods, f"docs/design.md names a module {name} that does not exist"
        actual = {t for m in mods for t in graph[m]} - left_out - set(mods)
        actual = {t.removeprefix("cueball.").split(".")[0] for t in actual}
        if actual != listed:
            wrong.append(f"{name}: the page says {sorted(listed)}, the code imports "
                         f"{sorted(actual)}")
    assert not wrong, "\n".join(wrong)
