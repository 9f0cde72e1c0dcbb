"""The import arrows of the package run down: models never reach up into the LightningModules.

Read from the source with ``ast`` (imports inside functions count too), so a lazy import that only
hides a cycle fails here as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "maeselect"
ORCHESTRATION = (
    "maeselect.pretrain",
    "maeselect.policy_module",
    "maeselect.policy",
    "maeselect.stage",
    "maeselect.train",
    "maeselect.eval",
)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of its code."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def _reaches(imported: set[str], targets: tuple[str, ...]) -> list[str]:
    return sorted(m for m in imported for t in targets if m == t or m.startswith(t + "."))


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
    imported = {m for m in imports_of(PACKAGE / "checkpoints.py") if m.startswith("maeselect")}
    assert imported <= {"maeselect.models.mvmae", "maeselect.models.mvmae.MVMAE"}, imported
    for reader in ("pretrain.py", "policy.py", "policy_module.py", "models/observation.py", "train.py"):
        assert _reaches(imports_of(PACKAGE / reader), ("maeselect.checkpoints",)), reader
