"""The package's import graph: no circle (lazy imports inside functions count; imports for
type checkers only do not), and every module imports on its own."""

import ast
import os
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "splinemotion"
#: Top-level modules and subpackages (``limits``: its files count as one node).
MODULES = sorted([p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"]
                 + [p.parent.name for p in PACKAGE.glob("*/__init__.py")])


SUBMODULES = sorted(f"{p.parent.name}.{p.stem}" for p in PACKAGE.glob("*/*.py")
                    if p.stem != "__init__")


def sources(module: str) -> list[Path]:
    folder = PACKAGE / module
    return sorted(folder.glob("*.py")) if folder.is_dir() else [PACKAGE / f"{module}.py"]


def _type_checking_only(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports_of(module: str) -> set[str]:
    """The package modules ``module`` imports at run time (anywhere in its code)."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if _type_checking_only(node):
            return
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            parts = node.module.split(".")
            if parts[0] == "splinemotion":
                found.update([parts[1]] if len(parts) > 1 else [a.name for a in node.names])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names
                         if a.name.startswith("splinemotion."))
        for child in ast.iter_child_nodes(node):
            visit(child)

    for path in sources(module):
        visit(ast.parse(path.read_text()))
    return (found & set(MODULES)) - {module}


def test_the_import_graph_has_no_circle():
    graph = {m: imports_of(m) for m in MODULES}
    assert graph["verify"] >= {"result", "robot"}  # (the walk finds imports at all)
    assert "limits" in graph["limiter"] and "collision" in graph["limits"]
    # the sweep filter and the stream share the limiter; the filter needs no streaming code
    assert "limiter" in graph["realtime"] and "limiter" in graph["filtering"]
    assert "realtime" not in graph["filtering"] | graph["limiter"]
    order: list[str] = []
    state: dict[str, str] = {}

    def walk(module: str, path: list[str]) -> None:
        state[module] = "open"
        for dependency in sorted(graph[module]):
            assert state.get(dependency) != "open", " -> ".join(path + [dependency])
            if dependency not in state:
                walk(dependency, path + [dependency])
        state[module] = "done"
        order.append(module)

    for module in MODULES:
        if module not in state:
            walk(module, [module])
    assert len(order) == len(MODULES)
    assert "verify" not in set().union(*(graph[m] for m in ("result", "collision", "robot")))


def test_every_module_imports_alone():
    """Each module imported first, in one interpreter with the package forgotten between
    them (third-party modules stay loaded: only the package's own order matters)."""
    script = (
        "import importlib, sys\n"
        f"for name in {MODULES + SUBMODULES!r}:\n"
        "    for loaded in [m for m in sys.modules if m.startswith('splinemotion')]:\n"
        "        del sys.modules[loaded]\n"
        "    importlib.import_module('splinemotion.' + name)\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr



def test_blas_runs_on_one_thread_whatever_was_imported_first():
    """numpy (and scipy's BLAS) loaded before splinemotion: still one thread each once it is
    imported (threadpoolctl); an explicit OPENBLAS_NUM_THREADS is the user's choice."""
    probe = ("import numpy, scipy.linalg, threadpoolctl; "
             "count = lambda: max(i['num_threads'] for i in threadpoolctl.threadpool_info() "
             "if i['user_api'] == 'blas'); before = count(); import splinemotion; "
             "print(before, count())")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")}
    before, after = subprocess.run([sys.executable, "-c", probe], env=env, check=True,
                                   capture_output=True, text=True).stdout.split()
    assert int(before) == min(os.cpu_count() or 1, 64)  # what OpenBLAS takes on its own
    assert int(after) == 1
    env["OPENBLAS_NUM_THREADS"] = "2"
    chosen = subprocess.run([sys.executable, "-c", probe], env=env, check=True,
                            capture_output=True, text=True).stdout.split()
    assert chosen == ["2", "2"]
