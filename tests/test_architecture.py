"""The package's layers: imports point one way, and each library stays in its layer.

Every ``import`` in ``wingbo/`` (module level and inside functions, read with ``ast``) must go
to a lower layer or stay inside its own unit; argparse and ``CommandError`` live only in
``wingbo.cli``; Ray is imported only in ``wingbo.parallel``; BoTorch and GPyTorch only where
models and test problems are (``optim``, ``surrogates``, ``problems``); no module imports
another module's private (underscore) names. docs/development.md describes
the layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "wingbo"

#: lowest first; a unit is a top-level module or sub-package of wingbo
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors",),
    ("_util", "constants"),
    ("space", "sampling"),
    ("physics",),
    ("problems",),
    ("surrogates",),
    ("optim",),
    ("records",),
    ("evaluators", "termination"),
    ("runner",),
    ("parallel", "plots"),
    ("jobs",),
    ("cli",),
)
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join(parts), path))
    return out


def unit_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "wingbo" else None


def imports(path: Path, module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, names, line) of every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            out.append((base, [a.name for a in node.names], node.lineno))
    return out


ALL = modules()


def test_every_unit_has_a_layer():
    units = {unit_of(m) for m, _ in ALL} - {None}
    assert units <= set(RANK), f"units without a layer: {sorted(units - set(RANK))}"


@pytest.mark.parametrize("module, path", ALL, ids=[m for m, _ in ALL])
def test_imports_point_down(module, path):
    src = unit_of(module)
    if src is None:  # wingbo/__init__.py: the lazy facade of public names
        return
    bad = []
    for target, _names, line in imports(path, module):
        dst = unit_of(target)
        if dst is None or dst == src:
            continue
        if RANK[dst] >= RANK[src]:
            bad.append(f"line {line}: {module} ({src}, layer {RANK[src]}) imports {target} ({dst}, layer {RANK[dst]})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module, path", ALL, ids=[m for m, _ in ALL])
def test_libraries_stay_in_their_layer(module, path):
    src = unit_of(module)
    text = path.read_text()
    problems = []
    for target, names, line in imports(path, module):
        top = target.split(".")[0]
        if top == "argparse" and src != "cli":
            problems.append(f"line {line}: argparse outside wingbo.cli")
        if top == "ray" and src != "parallel":
            problems.append(f"line {line}: ray outside wingbo.parallel")
        if top in ("botorch", "gpytorch", "linear_operator") and src not in ("optim", "surrogates", "problems"):
            problems.append(f"line {line}: {top} outside optim/surrogates/problems")
        if "CommandError" in names and src != "cli":
            problems.append(f"line {line}: CommandError outside wingbo.cli")
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        if private and target.startswith("wingbo") and target != module:
            problems.append(f"line {line}: imports private name(s) {private} from {target}")
    if src != "cli" and "CommandError" in text:
        problems.append("mentions CommandError outside wingbo.cli")
    assert not problems, "\n".join(problems)


def test_the_top_level_holds_at_most_a_dozen_modules():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 12, top
