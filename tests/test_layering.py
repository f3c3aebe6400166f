"""The package's imports point one way (STYLE.md): a module imports only from its own
layer or the layers below it, and never inside a function except where listed here."""

import ast
from pathlib import Path

import flowplan

ROOT = Path(flowplan.__file__).parent

#: lowest first; a module may import its own layer and any layer before it
LAYERS = [
    ("core",),
    ("data",),
    ("paths",),
    ("model",),
    ("checkpoint", "weights"),
    ("sampling",),
    ("refine",),
    ("train", "export"),
    ("planner",),
    ("eval",),
    ("sim",),
    ("bench",),
    ("viz",),
    ("demo",),
    ("cli",),
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}

#: function-local imports that are allowed: the CLI loads a command's handler when it runs
#: (``flowplan --help`` stays fast), and SUMO's modules load only where a simulation runs
#: (libsumo and traci are alternatives chosen at run time), and Ray only where ``--ray`` asks for
#: it (an optional extra)
LOCAL_OK_MODULES = {"flowplan.cli.main"}
LOCAL_OK_EXTERNAL = {"sumo", "sumolib", "libsumo", "traci", "ray"}


def modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        yield name, ast.parse(path.read_text(), str(path))


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "flowplan" or len(parts) == 1:
        return None  # flowplan itself (the version) is importable from anywhere
    return parts[1]


def imports(tree):
    """(module imported, line, inside a function)."""
    funcs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    local = {id(x) for f in funcs for x in ast.walk(f)}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            yield node.module, node.lineno, id(node) in local
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, id(node) in local


def test_every_package_has_a_layer():
    top = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    top |= {p.stem for p in ROOT.glob("*.py") if p.stem != "__init__"}
    assert top <= set(RANK), f"give these a layer in tests/test_layering.py: {sorted(top - set(RANK))}"


def test_imports_point_one_way():
    upward = []
    for name, tree in modules():
        here = layer_of(name)
        if here is None:
            continue
        for target, line, _ in imports(tree):
            there = layer_of(target)
            if there is not None and RANK[there] > RANK[here]:
                upward.append(f"{name}:{line} imports {target} ({here} -> {there})")
    assert not upward, "upward imports:\n" + "\n".join(upward)


def _graph() -> dict[str, set[str]]:
    """flowplan module -> the flowplan modules it imports (a package's import counts as its
    ``__init__``'s; a name imported from a package that is one of its modules counts as that module)."""
    names = {name for name, _ in modules()}
    edges: dict[str, set[str]] = {}
    for name, tree in modules():
        out = edges.setdefault(name, set())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("flowplan."):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    out.add(sub if sub in names else node.module)
            elif isinstance(node, ast.Import):
                out.update(a.name for a in node.names if a.name.startswith("flowplan."))
        out.discard(name)
        out &= names
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    cycles = _cycles(_graph())
    assert not cycles, "modules importing each other:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_no_function_local_imports():
    hidden = []
    for name, tree in modules():
        for target, line, local in imports(tree):
            if local and name not in LOCAL_OK_MODULES and target.split(".")[0] not in LOCAL_OK_EXTERNAL:
                hidden.append(f"{name}:{line} imports {target} inside a function")
    assert not hidden, "function-local imports hide edges:\n" + "\n".join(hidden)


def test_the_checks_catch_what_they_should():
    tree = ast.parse("from flowplan.cli.main import main\ndef f():\n    import flowplan.planner\n")
    assert sorted(imports(tree)) == [("flowplan.cli.main", 1, False), ("flowplan.planner", 3, True)]
    assert RANK[layer_of("flowplan.cli.main")] > RANK[layer_of("flowplan.data.types")]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    assert RANK["eval"] < RANK["sim"] < RANK["bench"]
