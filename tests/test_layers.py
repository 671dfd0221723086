"""The package's layers: imports run one way only (core <- control <- learn <- envs <- study <- cli)."""
import ast
from pathlib import Path

import pe_mujoco

PACKAGE = Path(pe_mujoco.__file__).parent
LAYERS = {"core": 1, "control": 2, "learn": 3, "envs": 4, "study": 5, "cli": 6, "__main__": 6}
SHIMS = {"suite", "gym", "pettingzoo", "__init__"}      # re-exports kept for users' imports


def _imported_modules(path: Path) -> set[str]:
    """Absolute pe_mujoco.* modules imported anywhere in a file (relative imports resolved)."""
    module = ".".join(("pe_mujoco", *path.relative_to(PACKAGE).with_suffix("").parts))
    package = module.rpartition(".")[0]          # a module's package; an __init__'s is its own folder
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            if target.startswith("pe_mujoco"):
                found.add(target)
                found.update(f"{target}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("pe_mujoco"))
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_imports_run_one_way():
    violations = []
    files = [p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).with_suffix("").parts[0] not in SHIMS]
    assert len(files) > 25
    for path in files:
        own = _layer(".".join(("pe_mujoco", *path.relative_to(PACKAGE).with_suffix("").parts)))
        for target in _imported_modules(path):
            layer = _layer(target)
            if own is not None and layer is not None and layer > own:
                violations.append(f"{path.relative_to(PACKAGE)} imports {target}")
    assert not violations, "imports that run upward:\n" + "\n".join(sorted(violations))


def test_layer_check_sees_an_upward_import(tmp_path):
    """The check itself can fail: an import from study/ inside core/ is found."""
    probe = PACKAGE / "core" / "_layer_probe.py"
    probe.write_text("from ..study import stats\n")
    try:
        assert any(t.startswith("pe_mujoco.study") for t in _imported_modules(probe))
        assert _layer("pe_mujoco.study.stats") > _layer("pe_mujoco.core._layer_probe")
    finally:
        probe.unlink()
