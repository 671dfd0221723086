"""The package's layers: imports run one way only, and no module imports itself through others.

Layers, lowest first: core <- control <- learn <- envs <- study <- cli. Inside study/ the rooms
are layers too: metrics <- runs <- pipeline <- reports <- studies <- bench. Every import counts,
a function's local import included: a cycle through a local import is still a cycle.
"""
import ast
from pathlib import Path

import pe_mujoco

PACKAGE = Path(pe_mujoco.__file__).parent
LAYERS = {"core": 1, "control": 2, "learn": 3, "envs": 4, "study": 5, "cli": 6, "__main__": 6}
STUDY_ROOMS = {"metrics": 0, "runs": 1, "pipeline": 2, "reports": 3, "studies": 4, "bench": 5}
SHIMS = {"suite", "gym", "pettingzoo", "__init__"}      # re-exports kept for users' imports


def module_name(path: Path, root: Path, package: str) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join((package, *parts))


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Every module of the package under `root` -> the package's modules it imports.

    `from A import n` is an edge to A.n where that is a module, else to A."""
    files = {module_name(p, root, package): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        base = name.split(".") if is_package else name.split(".")[:-1]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    parent = base[: len(base) - node.level + 1]
                    target = ".".join([*parent, *([node.module] if node.module else [])])
                else:
                    target = node.module or ""
                for alias in node.names:
                    full = f"{target}.{alias.name}"
                    edges.add(full if full in files else target)
            elif isinstance(node, ast.Import):
                edges.update(alias.name for alias in node.names)
        graph[name] = {edge for edge in edges if edge in files and edge != name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for edge in graph[node]:
            if edge not in index:
                visit(edge)
                low[node] = min(low[node], low[edge])
            elif edge in on_stack:
                low[node] = min(low[node], index[edge])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def rank(module: str) -> tuple | None:
    """A module's layer as (layer, room inside study/); None for the package's re-exports."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] in SHIMS:
        return None
    layer = LAYERS.get(parts[1])
    if layer is None:
        return None
    room = STUDY_ROOMS.get(parts[2]) if parts[1] == "study" and len(parts) > 2 else None
    return (layer, room if room is not None else -1)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Imports from a lower layer (or room) into a higher one."""
    found = []
    for module, edges in graph.items():
        own = rank(module)
        for target in edges:
            theirs = rank(target)
            if own is None or theirs is None:
                continue
            if theirs[0] > own[0] or (theirs[0] == own[0] == LAYERS["study"] and own[1] >= 0 and theirs[1] > own[1]):
                found.append(f"{module} imports {target}")
    return sorted(found)


def test_the_package_has_no_import_cycle_and_no_upward_import():
    graph = import_graph(PACKAGE, "pe_mujoco")
    assert len(graph) > 40
    assert "pe_mujoco.study.studies.compare" in graph and graph["pe_mujoco.study.studies.compare"]
    assert not import_cycles(graph), "import cycles:\n" + "\n".join(" <-> ".join(c) for c in import_cycles(graph))
    assert not upward_imports(graph), "imports that run upward:\n" + "\n".join(upward_imports(graph))


def test_every_study_module_lives_in_a_room():
    loose = [p.name for p in (PACKAGE / "study").glob("*.py") if p.stem not in ("__init__", "metrics")]
    assert not loose, f"modules of study/ outside its rooms: {loose}"


def _plant(root: Path, files: dict[str, str]) -> Path:
    for relative, text in files.items():
        path = root / "pe_mujoco" / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pe_mujoco"


def test_the_check_catches_a_planted_cycle_inside_one_layer(tmp_path):
    """A cycle inside core/ passes any layer-number comparison; the cycle check sees it."""
    root = _plant(tmp_path, {"__init__.py": "", "core/__init__.py": "",
                             "core/a.py": "from . import b\n",
                             "core/b.py": "def f():\n    from .c import g\n",
                             "core/c.py": "from .a import x\n",
                             "core/d.py": "from . import a\n"})
    graph = import_graph(root, "pe_mujoco")
    assert not upward_imports(graph)
    assert import_cycles(graph) == [["pe_mujoco.core.a", "pe_mujoco.core.b", "pe_mujoco.core.c"]]


def test_the_check_catches_a_planted_upward_import_across_layers_and_rooms(tmp_path):
    root = _plant(tmp_path, {"__init__.py": "", "core/__init__.py": "", "study/__init__.py": "",
                             "study/reports/__init__.py": "", "study/studies/__init__.py": "",
                             "core/x.py": "from ..study.reports import table\n",
                             "study/reports/table.py": "from ..studies.seeds import run\n",
                             "study/studies/seeds.py": "from ..reports import table\nfrom ...core import x\n"})
    graph = import_graph(root, "pe_mujoco")
    assert upward_imports(graph) == ["pe_mujoco.core.x imports pe_mujoco.study.reports.table",
                                     "pe_mujoco.study.reports.table imports pe_mujoco.study.studies.seeds"]
    assert len(import_cycles(graph)) == 1
