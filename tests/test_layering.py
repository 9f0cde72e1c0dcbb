"""The import arrows of the package run down the floors, and no modules import each other in a circle.

Read from the source with ``ast`` (imports inside functions count too), so a lazy import that only
hides a cycle or an upward arrow fails here as well. The floors are those of README.md's
architecture section, lowest first:

0. ``contract``, ``normalize``, ``checkpoints``, ``quiet`` (and the package itself): read by all;
1. the two sides: the task side (``sim``, ``data``) and the method side (``models``), which never
   import each other (they meet in ``contract``);
2. the LightningModules and their callbacks: ``pretrain``, ``policy_module``, ``stage``, ``metrics``;
3. what is built from a trained policy: ``policy`` (inference), ``compose``;
4. ``eval`` (closed loop, reports, the training callback);
5. ``train`` (the Lightning CLI).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "maeselect"
FLOORS: dict[str, int] = {
    "maeselect": 0,
    "maeselect.contract": 0,
    "maeselect.normalize": 0,
    "maeselect.checkpoints": 0,
    "maeselect.quiet": 0,
    "maeselect.sim": 1,
    "maeselect.data": 1,
    "maeselect.models": 1,
    "maeselect.pretrain": 2,
    "maeselect.policy_module": 2,
    "maeselect.stage": 2,
    "maeselect.metrics": 2,
    "maeselect.policy": 3,
    "maeselect.compose": 3,
    "maeselect.eval": 4,
    "maeselect.train": 5,
}
SIDES = {"maeselect.sim": "task", "maeselect.data": "task", "maeselect.models": "method"}
ORCHESTRATION = ("maeselect.pretrain", "maeselect.policy_module", "maeselect.policy", "maeselect.stage",
                 "maeselect.train", "maeselect.eval")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of its code (names as written)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def package_imports(path: Path) -> set[str]:
    """The package's modules ``path`` imports: ``from a.b import c`` is ``a.b.c`` when that is a
    module, else ``a.b``."""
    own = module_name(path)
    out = set()
    for name in imports_of(path):
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        # A module's own package runs first on import anyway; that arrow is not a choice of the module.
        if name and name != own and not own.startswith(name + "."):
            out.add(name)
    return out


GRAPH = {name: package_imports(path) for name, path in MODULES.items()}


def floor_of(module: str) -> int:
    best = max((p for p in FLOORS if module == p or module.startswith(p + ".")), key=len, default=None)
    assert best is not None, f"{module} sits on no floor: add it to FLOORS here and to README.md's floors"
    return FLOORS[best]


def side_of(module: str) -> str | None:
    return next((s for p, s in SIDES.items() if module == p or module.startswith(p + ".")), None)


def _reaches(imported: set[str], targets: tuple[str, ...]) -> list[str]:
    return sorted(m for m in imported for t in targets if m == t or m.startswith(t + "."))


def upward_arrows(graph: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every arrow to a higher floor, or across from one side to the other."""
    bad = []
    for module, targets in sorted(graph.items()):
        for target in sorted(targets):
            mine, theirs = side_of(module), side_of(target)
            if floor_of(target) > floor_of(module) or (mine and theirs and mine != theirs):
                bad.append(f"{module} -> {target}")
    return bad


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every circle a depth-first walk of ``graph`` meets."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    found = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                found.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    return found


def test_every_arrow_runs_down_or_sideways_on_its_floor():
    assert not upward_arrows(GRAPH), "upward or cross-side imports: " + "; ".join(upward_arrows(GRAPH))


def test_no_modules_import_each_other_in_a_circle():
    assert not circles(GRAPH), "import circles: " + "; ".join(" -> ".join(c) for c in circles(GRAPH))


def test_the_checks_see_a_circle_an_upward_arrow_and_a_lazy_import(tmp_path):
    graph = {
        "maeselect.models.a": {"maeselect.models.b", "maeselect.contract"},
        "maeselect.models.b": {"maeselect.models.a"},
        "maeselect.checkpoints": {"maeselect.models.a"},
        "maeselect.data.x": {"maeselect.models.a"},
    }
    assert circles(graph) == [["maeselect.models.a", "maeselect.models.b", "maeselect.models.a"]]
    assert upward_arrows(graph) == ["maeselect.checkpoints -> maeselect.models.a",
                                    "maeselect.data.x -> maeselect.models.a"]
    lazy = tmp_path / "lazy.py"
    lazy.write_text("def f():\n    from maeselect.policy_module import PolicyModule\n")
    assert "maeselect.policy_module.PolicyModule" in imports_of(lazy)


@pytest.mark.parametrize("path", sorted((PACKAGE / "models").rglob("*.py")), ids=lambda p: p.name)
def test_models_do_not_import_lightning_modules(path):
    imported = imports_of(path)
    assert not _reaches(imported, ORCHESTRATION), f"{path} imports {_reaches(imported, ORCHESTRATION)}"
    assert not _reaches(imported, ("lightning",)), f"{path} imports Lightning"


def test_policy_module_does_not_import_the_inference_policy():
    # policy.py wraps a PolicyModule; the arrow back would make the two a cycle.
    imported = imports_of(PACKAGE / "policy_module.py")
    assert not _reaches(imported, ("maeselect.policy",)), _reaches(imported, ("maeselect.policy",))


def test_checkpoint_formats_sit_below_everything_that_reads_them():
    imported = set(GRAPH["maeselect.checkpoints"])
    assert not imported, f"maeselect/checkpoints.py imports {imported}: it sits below every reader"
    for reader in ("pretrain.py", "policy.py", "policy_module.py", "models/observation.py", "train.py"):
        assert _reaches(imports_of(PACKAGE / reader), ("maeselect.checkpoints",)), reader
