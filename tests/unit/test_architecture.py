"""The layers point one way (docs/architecture.md): every import of every module, read with ast
(those inside functions too), against the dependency rules; and no import cycles anywhere. The
checker is run on the tree and on small planted trees, so it is shown to catch what it claims to."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.helpers import ROOT

OURS = ("core", "sim", "policy", "robot", "workers", "server")
# the part of server/ that workers may use: its data layer (database, storage, settings, logs, and
# the read models shared with the API)
SERVER_DATA_LAYER = (
    "server.db",
    "server.models",
    "server.storage",
    "server.settings",
    "server.logs",
    "server.demo_frames",
    "server.registry",
    "server.demo_selection",
    "server.evaluations",
    "server.robot_client",
)
HEAVY = ("torch", "pycolmap", "mujoco")


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, dotted
    target: str  # what it imports, dotted (a module, or a name inside one)
    line: int


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(root: Path, path: Path) -> list[Import]:
    mod = module_name(root, path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [Import(mod, a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the package
                pkg = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*pkg, base] if base else pkg)
            out += [Import(mod, f"{base}.{a.name}" if a.name != "*" else base, node.lineno) for a in node.names]
    return out


def all_imports(root: Path) -> list[Import]:
    out = []
    for top in OURS:
        for path in sorted((root / top).rglob("*.py")) if (root / top).is_dir() else []:
            out += imports_of(root, path)
    return out


def _within(target: str, prefixes: tuple[str, ...]) -> bool:
    return any(target == p or target.startswith(p + ".") for p in prefixes)


def violation(imp: Import) -> str | None:
    """Why this import breaks a rule of docs/architecture.md, or None."""
    src, t = imp.module.split(".")[0], imp.target
    ours = t.split(".")[0] in OURS
    if src == "core":
        if ours and not _within(t, ("core",)):
            return "core imports nothing of ours"
        if not ours and _within(t, (*HEAVY, "cv2", "sqlalchemy", "fastapi", "celery")):
            return "core is NumPy (and PyAV for video) only"
    elif src == "sim":
        if ours and not _within(t, ("core", "sim")):
            return "sim imports core only"
    elif src == "policy":
        if ours and not _within(t, ("core", "policy")):
            return "policy imports core only"
        if _within(t, ("mujoco", "pycolmap", "sqlalchemy", "celery")):
            return "policy is torch only: no simulator, reconstruction, database or Celery"
    elif src == "robot":
        if _within(t, ("server", "workers")):
            return "robot never imports server or workers (it talks HTTP)"
        if _within(t, ("sim",)) and not imp.module.startswith("robot.drivers.sim"):
            return "robot imports sim only inside its simulated drivers (robot.drivers.sim*)"
    elif src == "workers":
        if _within(t, ("robot",)):
            return "workers drive the robot over HTTP, never by import"
        if _within(t, ("server",)) and not _within(t, SERVER_DATA_LAYER):
            return f"workers import only server's data layer ({', '.join(SERVER_DATA_LAYER)})"
    elif src == "server":
        if _within(t, HEAVY):
            return "server never imports torch, pycolmap or mujoco"
        if _within(t, ("sim", "policy", "robot")):
            return "server imports core and its own modules only"
        if _within(t, ("workers",)) and not (imp.module == "server.queue" and _within(t, ("workers.celery_app",))):
            return "server reaches workers only through the task-queue module (server.queue → workers.celery_app)"
    return None


def violations(root: Path) -> list[str]:
    return [f"{i.module}:{i.line} imports {i.target}: {why}" for i in all_imports(root) if (why := violation(i))]


def module_graph(root: Path) -> dict[str, set[str]]:
    """Module → the modules of ours it imports (a name inside a module counts as that module)."""
    modules = {module_name(root, p) for top in OURS if (root / top).is_dir() for p in (root / top).rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for imp in all_imports(root):
        t = imp.target
        while t and t not in modules:
            t = t.rpartition(".")[0]
        if t and t != imp.module and (root / Path(*t.split("."))).is_dir() is False:
            graph[imp.module].add(t)  # packages' __init__ modules are left out: importing a submodule runs them
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_tree_keeps_the_dependency_rules():
    assert violations(ROOT) == []


def test_the_tree_has_no_import_cycles():
    assert cycles(module_graph(ROOT)) == []


def _plant(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        ({"core/geometry.py": "from server.models import Demo\n"}, "core imports nothing of ours"),
        ({"core/geometry.py": "def f():\n    import torch\n"}, "core is NumPy"),
        ({"sim/world.py": "from workers.video import frames\n"}, "sim imports core only"),
        ({"policy/train.py": "import sim.env\n"}, "policy imports core only"),
        ({"robot/control.py": "from sim.env import GrabberEnv\n"}, "only inside its simulated drivers"),
        ({"robot/service.py": "from server import models\n"}, "robot never imports server"),
        ({"workers/fingers/job.py": "from server import labels as L\n"}, "only server's data layer"),
        ({"server/cli.py": "def f():\n    from workers.fingers.train import train\n"}, "task-queue module"),
        ({"server/viewer.py": "import mujoco\n"}, "never imports torch"),
        ({"server/queue.py": "from ..workers import celery_app\n"}, None),  # resolved, and allowed there
    ],
)
def test_a_planted_violation_is_caught(tmp_path, files, expected):
    found = violations(_plant(tmp_path, files))
    if expected is None:
        assert found == []
    else:
        assert len(found) == 1 and expected in found[0], found


def test_allowed_imports_pass(tmp_path):
    root = _plant(
        tmp_path,
        {
            "robot/drivers/sim.py": "from sim.env import GrabberEnv\nfrom core.action import Action\n",
            "workers/fingers/job.py": (
                "from server.models import FingerModel\nfrom server.storage import get_blob_store\n"
            ),
            "server/queue.py": "from workers.celery_app import app\n",
            "policy/runtime.py": "import torch\nfrom core.action import ACTION_LAYOUT\n",
        },
    )
    assert violations(root) == []


def test_a_planted_cycle_is_caught_even_through_lazy_imports(tmp_path):
    root = _plant(
        tmp_path,
        {
            "workers/__init__.py": "",
            "workers/a.py": "from workers.b import g\n",
            "workers/b.py": "def g():\n    from workers import a\n",
            "workers/c.py": "from workers.a import x\n",
        },
    )
    assert cycles(module_graph(root)) == [["workers.a", "workers.b"]]
