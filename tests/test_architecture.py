"""The tree's shape (docs/architecture.md): who may import whom, no private access across modules."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("suction_gym", "agents", "scripts")


def _python_files(*folders: str) -> list[Path]:
    return sorted(p for folder in folders for p in (ROOT / folder).rglob("*.py"))


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _violations(folder: str, forbidden: tuple[str, ...]) -> list[str]:
    found = []
    for path in _python_files(folder):
        for module in _imported_modules(path):
            if any(module == f or module.startswith(f + ".") for f in forbidden):
                found.append(f"{path.relative_to(ROOT)} imports {module}")
    return found


def test_the_environment_package_never_imports_agents() -> None:
    assert _violations("suction_gym", ("agents", "scripts")) == []


def test_agents_never_import_the_simulator() -> None:
    """Agents know the nominal task, their calibration and the observations, not MuJoCo's state."""
    allowed_in_experiments = "agents/experiments"
    found = [v for v in _violations("agents", ("suction_gym.sim", "suction_gym.envs", "mujoco", "scripts"))
             if not v.startswith(allowed_in_experiments)]
    assert found == []


def test_the_neutral_mechanics_module_imports_no_simulator_and_no_environment() -> None:
    found = _violations("suction_gym/mechanics", ("suction_gym.sim", "suction_gym.envs", "suction_gym.hardware",
                                                  "mujoco", "gymnasium"))
    assert found == []


def test_tasks_do_not_import_the_simulator() -> None:
    assert [m for m in _imported_modules(ROOT / "suction_gym" / "tasks.py") if m.startswith("suction_gym.sim")] == []


def test_no_sys_path_manipulation() -> None:
    offenders = [str(p.relative_to(ROOT)) for p in _python_files(*PACKAGES, "tests")
                 if "sys.path.insert" in p.read_text() and p.name != Path(__file__).name]
    assert offenders == []


class _ForeignPrivateAccess(ast.NodeVisitor):
    """Attribute reads ``x._name`` where ``x`` is not ``self``/``cls`` nor an instance made in the same module."""

    def __init__(self) -> None:
        self.hits: list[tuple[int, str]] = []

    def visit_Attribute(self, node: ast.Attribute) -> None:
        name = node.attr
        if name.startswith("_") and not name.startswith("__"):
            base = node.value
            if not (isinstance(base, ast.Name) and base.id in {"self", "cls"}):
                self.hits.append((node.lineno, ast.unparse(node)))
        self.generic_visit(node)


def _private_names_defined(path: Path) -> set[str]:
    """Private attribute names a module defines itself (methods, assignments to self._x)."""
    text = path.read_text()
    return set(re.findall(r"def (_[a-z]\w*)", text)) | set(re.findall(r"self\.(_[a-z]\w*)\s*[:=]", text))


#: third-party private names one module may read: MuJoCo's bindings expose a struct's C address as ``_address``
#: (their interop handle, asserted by their own tests), which the compiled step hands to MuJoCo's C functions
THIRD_PARTY_PRIVATE = {"suction_gym/sim/kernels.py": {"_address"}}


@pytest.mark.parametrize("folder", PACKAGES)
def test_no_private_access_across_modules(folder: str) -> None:
    """``obj._x`` is allowed only for names the same module defines (its own class's instances)."""
    offenders = []
    for path in _python_files(folder):
        own = _private_names_defined(path) | THIRD_PARTY_PRIVATE.get(str(path.relative_to(ROOT)), set())
        visitor = _ForeignPrivateAccess()
        visitor.visit(ast.parse(path.read_text(), filename=str(path)))
        for line, expression in visitor.hits:
            if expression.rsplit(".", 1)[1] not in own:
                offenders.append(f"{path.relative_to(ROOT)}:{line}: {expression}")
    assert offenders == []


def test_no_absolute_machine_paths() -> None:
    pattern = re.compile(r"/(work|home|root|Users)/[A-Za-z]")
    offenders = [str(p.relative_to(ROOT)) for p in _python_files(*PACKAGES) if pattern.search(p.read_text())]
    assert offenders == []
