"""What a user imports at run time pulls in no training or evaluation code, and no module imports itself
through others (issue 21: a house that shows itself)."""
import ast
import graphlib
import subprocess
import sys
from pathlib import Path

import pytest

RUN_TIME = ["grasping.contact_graspnet.inference", "grasping.rescore", "grasping.antipodal", "grasping.system",
            "grasping.api", "grasping.types", "grasping.gripper", "grasping.camera"]
TRAINING = ("evaluate", "evaluate_real", "train", "train_config", "compare", "curves", "rescore_train", "bench", "bench_predict",
            "bench_service", "data", "benchmarks")


@pytest.mark.parametrize("module", RUN_TIME)
def test_run_time_modules_do_not_import_training_code(module):
    code = ("import importlib, sys; importlib.import_module(%r); "
            "print(sorted(k for k in sys.modules if k.startswith('grasping.') and k.split('.')[1] in %r))"
            % (module, TRAINING))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def _project_imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules that ``path`` imports anywhere in it (at the top or inside functions), leaving out
    ``if TYPE_CHECKING:`` blocks, which only type checkers read."""
    tree = ast.parse(path.read_text())
    skipped = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(
        block.test) for n in ast.walk(block)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return found & modules


def test_no_import_cycles():
    root = Path(__file__).resolve().parents[2]
    files = {}
    for package in ("grasping", "pickplace"):
        for path in (root / package).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
            files[name] = path
    graph = {name: _project_imports(path, set(files)) - {name} for name, path in files.items()}
    assert sum(map(len, graph.values())) > 100  # the scan sees the project's imports
    try:
        list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as e:
        pytest.fail("import cycle: " + " -> ".join(e.args[1]))
