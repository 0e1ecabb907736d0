"""The layers, one way: no module imports a layer above its own (docs/layout.md).

Imports are read with ``ast``, top-level and inside functions alike (the package imports lazily),
so the rule holds whether or not a code path runs in the tests.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "src" / "fwflock"
LAYOUT = Path(__file__).resolve().parent.parent / "docs" / "layout.md"

# Lowest first. A module may import its own layer and those below it, never one above.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("config", ("fwflock.config",)),
    ("support", ("fwflock.checks", "fwflock.compiling", "fwflock.registry", "fwflock.outputs")),
    ("sim", ("fwflock.sim",)),
    ("mdp", ("fwflock.mdp", "fwflock")),  # the package root re-exports the configs, Flock and FlockEnv
    ("safety", ("fwflock.safety",)),
    ("nets", ("fwflock.nets",)),
    ("deploy", ("fwflock.deploy",)),
    ("train", ("fwflock.train",)),
    ("eval", ("fwflock.eval",)),
    ("highfi", ("fwflock.highfi",)),
    ("mavlink", ("fwflock.mavlink",)),
    ("gcs", ("fwflock.gcs",)),
    ("reproduce", ("fwflock.reproduce",)),
    ("cli", ("fwflock.cli",)),
)
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}
OWNER = {module: name for name, modules in LAYERS for module in modules}


def _module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str, root: Path = PACKAGE) -> bool:
    file = root.parent / name.replace(".", "/")
    return (file / "__init__.py").is_file() or file.with_suffix(".py").is_file()


def layer_of(module: str) -> str | None:
    """The layer of ``fwflock.a.b``: that of its closest listed parent (the root only by its own name)."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in OWNER and (name != "fwflock" or module == "fwflock"):
            return OWNER[name]
    return None


def imports(path: Path, root: Path = PACKAGE) -> list[tuple[int, str]]:
    """``(line, fwflock module)`` for every import in the file, at any depth."""
    module = _module_name(path, root)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from .x import y
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:  # `from fwflock.eval import policy` imports the module fwflock.eval.policy
                sub = f"{target}.{a.name}"
                found.append((node.lineno, sub if _is_module(sub, root) else target))
    return [(line, name) for line, name in dict.fromkeys(found) if name == "fwflock" or name.startswith("fwflock.")]


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_layer():
    missing = [_module_name(p) for p in MODULES if layer_of(_module_name(p)) is None]
    assert not missing, f"add these modules to LAYERS in tests/test_layers.py (and docs/layout.md): {missing}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_no_import_reaches_a_higher_layer(path):
    module = _module_name(path)
    own = layer_of(module)
    bad = []
    for line, target in imports(path):
        theirs = layer_of(target)
        if theirs is None:
            bad.append(f"{module}:{line} imports {target}, which has no layer in LAYERS")
        elif RANK[theirs] > RANK[own]:
            bad.append(f"{module}:{line} (layer {own}) imports {target} (layer {theirs}, higher)")
    assert not bad, "a lower layer imports a higher one:\n" + "\n".join(bad)


def test_the_checker_sees_local_and_relative_imports(tmp_path):
    fake = tmp_path / "fwflock"
    (fake / "sim").mkdir(parents=True)
    (fake / "eval").mkdir()
    for p in (fake / "__init__.py", fake / "sim" / "__init__.py", fake / "eval" / "__init__.py"):
        p.write_text("")
    (fake / "eval" / "policy.py").write_text("")
    src = fake / "sim" / "flock.py"
    src.write_text("def f():\n    from fwflock.eval import policy\n    from ..eval import rule\n")
    assert imports(src, fake) == [(2, "fwflock.eval.policy"), (3, "fwflock.eval")]


def test_the_layout_page_states_this_order():
    order = " → ".join(name for name, _ in LAYERS)
    assert f"`{order}`" in LAYOUT.read_text(), f"docs/layout.md must state the order `{order}`"
