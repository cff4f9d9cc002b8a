"""The library's layers (README, "Architecture"): every module imports only its own package and the layers below
it, lazy (function-level) imports included, and the packages form no import cycle."""

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "bishtorch"

# package (or top-level module) -> layer; a module may import its own package and lower layers only
LAYERS = {
    # 1. structures, kernels, robot, the sensor's data, small utilities
    "structures": 1, "ops": 1, "robot": 1, "sensor": 1, "config": 1, "device": 1, "paths": 1, "provenance": 1,
    "metrics": 1, "viz": 1, "errors": 1, "checks": 1, "threads": 1, "memory": 1,
    # 2. datasets, file formats, the image pipeline
    "data": 2, "io": 2, "pipeline": 2,
    # 3. perception and simulation
    "perception": 3, "scene": 3,
    # 4. grasps and motion
    "grasp": 4, "plan": 4,
    # 5. the one scene-to-grasp orchestration
    "task": 5,
    # 6. experiments
    "eval": 6,
    # 7. the command line (Hydra lives only here), and beside it the testing helpers (golden checker, naive
    # references, shared test scenes) and the benchmarks: not layers of the library, they may use all of it
    "cli": 7, "__main__": 7, "testing": 7, "_reference": 7, "benchmarks": 7,
}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, mod: str | None = None) -> list[tuple[str, int]]:
    """Every ``bishtorch`` module imported anywhere in the file (top level, in functions, under ``if``)."""
    tree = ast.parse(path.read_text())
    mod = _module(path) if mod is None else mod
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((target, node.lineno))
            out += [(f"{target}.{a.name}", node.lineno) for a in node.names
                    if (ROOT.parent / f"{target}.{a.name}".replace(".", "/")).is_dir()
                    or (ROOT.parent / (f"{target}.{a.name}".replace(".", "/") + ".py")).is_file()]
    return [(t, n) for t, n in out if t == "bishtorch" or t.startswith("bishtorch.")]


def _package(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


FILES = sorted(ROOT.rglob("*.py"))


def test_every_package_has_a_layer():
    missing = sorted({_package(_module(p)) for p in FILES} - set(LAYERS) - {None})
    assert not missing, f"give these packages a layer in tests/test_layers.py and the README: {missing}"


def test_no_upward_import():
    bad = []
    for path in FILES:
        src = _package(_module(path))
        if src is None:
            continue
        for target, line in _imports(path):
            dst = _package(target)
            if dst is None:          # ``import bishtorch`` / ``from bishtorch import x``: x is checked on its own
                continue
            if dst != src and LAYERS[dst] > LAYERS[src]:
                bad.append(f"{path.relative_to(ROOT.parent)}:{line}: {src} (layer {LAYERS[src]}) imports {target} "
                           f"(layer {LAYERS[dst]})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def _package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = defaultdict(set)
    for path in FILES:
        src = _package(_module(path))
        for target, _ in _imports(path):
            dst = _package(target)
            if src is not None and dst is not None and dst != src:
                graph[src].add(dst)
    return graph


def test_no_import_cycle_among_packages():
    graph = _package_graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (cycle := visit(m)):
                return cycle
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (cycle := visit(n)):
            pytest.fail("import cycle: " + " -> ".join(cycle))


def test_hydra_only_in_the_cli():
    bad = [f"{p.relative_to(ROOT.parent)}:{line}" for p in FILES if _package(_module(p)) not in ("cli",)
           for line, text in enumerate(p.read_text().splitlines(), 1)
           if text.lstrip().startswith(("import hydra", "from hydra", "from omegaconf", "import omegaconf"))]
    assert not bad, f"Hydra / OmegaConf outside bishtorch/cli: {bad}"


def test_no_library_file_over_600_lines():
    over = [f"{p.relative_to(ROOT.parent)}: {n}" for p in FILES if (n := len(p.read_text().splitlines())) > 600]
    assert not over, f"split these modules along their seams: {over}"


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import torch\n\ndef f():\n    from bishtorch.task import grasp_task\n    from ..plan import rrt\n")
    found = _imports(f, "bishtorch.grasp.m")
    assert ("bishtorch.task", 4) in found and ("bishtorch.plan", 5) in found and ("bishtorch.plan.rrt", 5) in found
