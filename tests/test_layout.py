"""The package's architecture rules, read from the source (no module is imported here).

* Layers import downwards only (lazy imports inside functions and ``TYPE_CHECKING``
  imports count too), and no two modules import each other, directly or in a ring.
* No module is longer than 600 lines.
* PyBullet is imported by ``swarm_env/robots/world.py`` alone.
* Every layer checks its arguments through :mod:`swarm_env.validation`.
* Error classes live in :mod:`swarm_env.errors`; no code matches an error's message text.
* No code raises a built-in exception class on purpose: every deliberate error is a
  :class:`~swarm_env.errors.SwarmEnvError` (which keeps its built-in base).
"""

from __future__ import annotations

import ast
import builtins
import re
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "swarm_env"
MAX_LINES = 600

#: Layer of each subpackage / base module; a module may import its own layer or lower.
LAYERS = {
    "swarm_env.errors": 0,
    "swarm_env.validation": 0,
    "swarm_env.assets": 0,
    "swarm_env.agents": 0,
    "swarm_env.allocation": 1,
    "swarm_env.core": 2,
    "swarm_env.output": 3,
    "swarm_env.robots": 4,
    "swarm_env.scenarios": 5,
    "swarm_env.envs": 6,
    "swarm_env.studies": 7,
    "swarm_env.rl": 8,
    "swarm_env.cli": 9,
    "swarm_env": 10,  # the package root re-exports the public API
}
NUMPY_LAYERS = ("swarm_env.allocation", "swarm_env.core")
ENGINE_MODULE = "swarm_env.robots.world"


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    assets = ROOT / "assets" / "__init__.py"
    found["swarm_env.assets"] = assets
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports (anywhere in the file), resolved to known modules."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        for target in targets:
            # the longest known module the import names
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            # a module's own parent packages count too (a lazy import back into a parent
            # package is a cycle); only the root package, which imports nothing, is left out
            if target and target != name and target != "swarm_env":
                out.add(target)
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> int | None:
    """The layer of a module (its own, or its closest parent package's); None if none."""
    while name and name not in LAYERS:
        name = name.rpartition(".")[0]
    return LAYERS.get(name)


def test_every_module_has_a_layer():
    missing = sorted(name for name in MODULES if _layer(name) is None)
    assert not missing, f"modules outside every layer: {missing}"
    assert _layer("swarm_env_unrelated.module") is None  # the check can fail


def test_imports_point_down_only():
    upward = sorted(
        f"{src} (layer {_layer(src)}) imports {dst} (layer {_layer(dst)})"
        for src, dsts in GRAPH.items()
        for dst in dsts
        if _layer(dst) > _layer(src)
    )
    assert not upward, "\n".join(upward)


def test_no_import_cycles():
    # Tarjan's strongly connected components; any component of size > 1 is a cycle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_layer_rules_catch_a_violation():
    # the checks above must be able to fail: an upward and a cyclic edge are seen
    GRAPH["swarm_env.core.model"].add("swarm_env.envs.base")
    try:
        with pytest.raises(AssertionError):
            test_imports_point_down_only()
        GRAPH["swarm_env.allocation"].add("swarm_env.core.simulation")
        with pytest.raises(AssertionError):
            test_no_import_cycles()
    finally:
        GRAPH["swarm_env.core.model"].discard("swarm_env.envs.base")
        GRAPH["swarm_env.allocation"].discard("swarm_env.core.simulation")


BENCHMARKS = sorted((ROOT / "benchmarks").glob("*.py"))


@pytest.mark.parametrize(
    "path",
    sorted(MODULES.values()) + BENCHMARKS,
    ids=lambda p: p.relative_to(ROOT).as_posix(),
)
def test_module_length(path):
    lines = path.read_text().count("\n")
    assert lines <= MAX_LINES, f"{path.relative_to(ROOT)} has {lines} lines (at most {MAX_LINES})"


def test_numpy_layers_never_import_the_engine_or_anything_above():
    for src, dsts in GRAPH.items():
        if src.startswith(NUMPY_LAYERS):
            assert all(_layer(d) <= _layer(src) for d in dsts), (src, dsts)
    importers = sorted(
        name
        for name, path in MODULES.items()
        if any(
            (isinstance(n, ast.Import) and any(a.name.split(".")[0] == "pybullet" for a in n.names))
            or (isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "pybullet")
            for n in ast.walk(ast.parse(path.read_text()))
        )
    )
    assert importers == [ENGINE_MODULE]


def test_every_layer_uses_the_shared_argument_checks():
    users = defaultdict(set)
    for src, dsts in GRAPH.items():
        if "swarm_env.validation" in dsts:
            users[_layer(src)].add(src)
    layers_with_code = {
        _layer(n)
        for n in MODULES
        if _layer(n) not in (0, LAYERS["swarm_env"]) and MODULES[n].stat().st_size > 0
    }
    missing = sorted(name for name, rank in LAYERS.items() if rank in layers_with_code - set(users))
    assert not missing, f"layers without swarm_env.validation: {missing}"


def _exception_classes() -> list[tuple[str, str]]:
    found = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b).rpartition(".")[2] for b in node.bases}
                if any(b.endswith(("Error", "Exception", "Warning")) for b in bases):
                    found.append((name, node.name))
    return found


def test_error_classes_live_in_errors_module():
    stray = [(m, c) for m, c in _exception_classes() if m != "swarm_env.errors"]
    assert not stray, stray


def test_error_classes_are_builtin_catchable():
    import swarm_env.errors as errors

    for _, cls_name in _exception_classes():
        cls = getattr(errors, cls_name)
        if cls is errors.SwarmEnvError:
            continue
        builtin = (ValueError, TypeError, RuntimeError, FileNotFoundError, AttributeError, Warning)
        assert issubclass(cls, builtin), cls_name


def _matches_message(handler: ast.ExceptHandler) -> list[int]:
    """Lines in ``handler`` that read its exception's text: ``str(exc)`` in a comparison
    (``in``, ``==``), ``str(exc).startswith/endswith/find(...)``, or ``exc.args``."""
    name = handler.name
    lines = []

    def is_text(node: ast.AST) -> bool:
        return (
            isinstance(node, ast.Call)
            and ast.unparse(node.func) in ("str", "repr")
            and len(node.args) == 1
            and ast.unparse(node.args[0]) == name
        )

    for node in ast.walk(handler):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(is_text(s) or ast.unparse(s).startswith(f"{name}.args") for s in sides):
                lines.append(node.lineno)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if is_text(node.func.value) and node.func.attr in ("startswith", "endswith", "find"):
                lines.append(node.lineno)
        elif isinstance(node, ast.Attribute) and node.attr == "args":
            if ast.unparse(node.value) == name:
                lines.append(node.lineno)
    return sorted(set(lines))


def test_message_rule_catches_every_form():
    caught = [
        "try: f()\nexcept ValueError as exc:\n    if 'bad' in str(exc): pass",
        "try: f()\nexcept ValueError as exc:\n    if str(exc).startswith('bad'): pass",
        "try: f()\nexcept ValueError as exc:\n    if exc.args[0] == 'bad': pass",
        "try: f()\nexcept ValueError as exc:\n    ok = str(exc) == 'bad'",
    ]
    for src in caught:
        handler = next(n for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ExceptHandler))
        assert _matches_message(handler), src
    fine = "try: f()\nexcept ValueError as exc:\n    raise TypeError(f'{exc}') from exc"
    handler = next(n for n in ast.walk(ast.parse(fine)) if isinstance(n, ast.ExceptHandler))
    assert not _matches_message(handler)


def test_no_code_matches_error_messages():
    offenders = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler) and node.name is not None:
                offenders += [f"{name}:{line}" for line in _matches_message(node)]
    assert not offenders, offenders


#: Every built-in exception class (``ValueError``, ``KeyError``, ``OSError``, ...).
BUILTIN_ERRORS = frozenset(
    name
    for name, value in vars(builtins).items()
    if isinstance(value, type) and issubclass(value, BaseException)
)


def _protocol_raise(name: str, raise_node: ast.Raise, func: ast.AST | None) -> bool:
    """Whether a built-in ``name`` raised here is one Python's own protocols ask for.

    * ``NotImplementedError`` as the whole body of a method (after its docstring): the
      stub of an abstract hook that a subclass overrides; it is never a user's error.
    * ``AttributeError`` in a ``__getattr__`` (a module's lazy exports, PEP 562):
      ``hasattr`` and ``getattr(obj, name, default)`` rely on it for every unknown name.

    A bare ``raise`` and ``raise exc`` of a caught object re-raise what something else
    raised, so they are not looked at here at all.
    """
    if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return False
    if name == "NotImplementedError":
        body = func.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        return body == [raise_node]
    return name == "AttributeError" and func.name == "__getattr__"


def _builtin_raises(source: str) -> list[tuple[int, str]]:
    """``(line, class)`` of every raise of a built-in exception class outside a protocol."""
    found: list[tuple[int, str]] = []

    def visit(node: ast.AST, func: ast.AST | None) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Raise) and child.exc is not None:
                target = child.exc.func if isinstance(child.exc, ast.Call) else child.exc
                name = ast.unparse(target).removeprefix("builtins.")
                if name in BUILTIN_ERRORS and not _protocol_raise(name, child, func):
                    found.append((child.lineno, name))
            inner = child if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            visit(child, inner)

    visit(ast.parse(source), None)
    return found


def _builtin_raise_offenders(sources: dict[str, str]) -> list[str]:
    return [
        f"{name}:{line} raises {cls}"
        for name, source in sources.items()
        for line, cls in _builtin_raises(source)
    ]


def test_deliberate_errors_are_swarm_env_errors():
    # A caller catches SwarmEnvError (or a class of swarm_env.errors) for every error the
    # package raises on purpose; each class keeps the built-in base the old code raised.
    sources = {name: path.read_text() for name, path in MODULES.items()}
    offenders = _builtin_raise_offenders(sources)
    assert not offenders, "use a class of swarm_env.errors:\n" + "\n".join(offenders)


def test_builtin_raise_rule_catches_a_violation():
    sources = {name: path.read_text() for name, path in MODULES.items()}
    planted = "\n\ndef _planted(x):\n    raise ValueError(f'bad {x}')\n"
    sources["swarm_env.core.model"] += planted
    assert any(o.startswith("swarm_env.core.model:") for o in _builtin_raise_offenders(sources))
    caught = [
        "def f(x):\n    raise ValueError(f'bad {x}')",
        "def f():\n    raise RuntimeError",
        "import builtins\ndef f():\n    raise builtins.TypeError('x')",
        "raise KeyError('k')",
        "def f():\n    if g():\n        raise FileNotFoundError('p')",
        "def f():\n    x = g()\n    raise NotImplementedError(x)",  # not an abstract stub
        "def attr(name):\n    raise AttributeError(name)",  # not a __getattr__
        "def __getattr__(name):\n    def inner():\n        raise IndexError(name)",
    ]
    for src in caught:
        assert _builtin_raises(src), src
    allowed = [
        "def f():\n    try:\n        g()\n    except OSError:\n        raise",
        "def f(exc):\n    raise exc from None",
        "class A:\n    def hook(self):\n        'Overridden.'\n        raise NotImplementedError",
        "def __getattr__(name):\n    raise AttributeError(name)",
        "from swarm_env.errors import SolverError\ndef f():\n    raise SolverError('x')",
    ]
    for src in allowed:
        assert not _builtin_raises(src), src


def _readme_tree() -> str:
    """The package tree of the README (the code block after ``### The tree``)."""
    text = (ROOT / "README.md").read_text()
    start = text.index("```\n", text.index("### The tree")) + 4
    return text[start : text.index("```", start)]


def _missing_from_tree(tree: str, modules: list[str]) -> list[str]:
    """The modules (paths inside ``swarm_env/``) that ``tree`` does not name.

    A module of the package's root is named by its file name (``errors.py``); one of a
    subpackage by its bare name anywhere in that subpackage's lines (from ``  core/`` to
    the next folder at that depth); one of a nested package after ``envelope/`` there.
    """
    blocks: dict[str, str] = {}
    current = None
    for line in tree.splitlines():
        head = line[2:].split(" ", 1)[0] if line.startswith("  ") and line[2] != " " else ""
        if head.endswith("/"):
            current = head[:-1]
            blocks[current] = ""
        elif not line.startswith(" "):
            current = None  # a top-level line (assets/, swarm_env/, ...)
        if current is not None:
            blocks[current] += line + "\n"
    missing = []
    for module in modules:
        *folders, file = module.split("/")
        stem = file.removesuffix(".py")
        if not folders:
            named = f"  {file}" in tree
        else:
            text = blocks.get(folders[0], "")
            for inner in folders[1:]:
                text = text[text.index(f"{inner}/") :] if f"{inner}/" in text else ""
            named = stem == "__init__" or re.search(rf"\b{re.escape(stem)}\b", text) is not None
        if not named:
            missing.append(module)
    return missing


def _package_modules() -> list[str]:
    return sorted(p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py"))


def test_readme_tree_names_every_module():
    missing = _missing_from_tree(_readme_tree(), _package_modules())
    assert not missing, f"modules missing from the README's tree: {missing}"


def test_readme_tree_rule_catches_a_missing_module():
    tree = _readme_tree()
    modules = _package_modules()
    planted = ["core/planted_module.py", "studies/envelope/planted.py", "planted.py"]
    assert _missing_from_tree(tree, modules + planted) == planted
    # a module named under another folder does not count for its own
    assert _missing_from_tree(tree.replace("kernels (", "(", 1), modules) == ["core/kernels.py"]
