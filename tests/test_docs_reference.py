"""Every public name that ``wingbo`` or one of its subpackages exports has an entry in the API
reference (a ``::: package.name`` directive in ``docs/reference/*.md``), so a new export without
documentation fails here. The exports are read with ``ast``: nothing is imported."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "wingbo"
REFERENCE = ROOT / "docs" / "reference"


def _assigned(tree: ast.Module, name: str):
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(getattr(t, "id", None) == name for t in targets) and node.value is not None:
            try:
                return ast.literal_eval(node.value)
            except ValueError:  # not a literal: wingbo's own ``sorted(_EXPORTS) + [...]``
                return None
    return None


def package_exports() -> dict[str, list[str]]:
    """package -> the names in its ``__init__``'s ``__all__`` (private packages left out)."""
    out = {}
    for init in sorted(PACKAGE.rglob("__init__.py")):
        rel = init.parent.relative_to(ROOT)
        if any(part.startswith("_") for part in rel.parts):
            continue
        tree = ast.parse(init.read_text())
        names = _assigned(tree, "__all__") or list(_assigned(tree, "_EXPORTS") or ())
        if names:
            out[".".join(rel.parts)] = [n for n in names if not n.startswith("__")]
    return out


def directives() -> set[str]:
    return {m for page in REFERENCE.glob("*.md") for m in re.findall(r"^::: ([\w.]+)", page.read_text(), flags=re.M)}


def test_the_exports_are_found():
    exports = package_exports()
    assert {"wingbo", "wingbo.physics", "wingbo.records", "wingbo.surrogates", "wingbo.optim.bo"} <= set(exports)
    assert "HoverProblem" in exports["wingbo"] and "read_run" in exports["wingbo.records"]


def test_every_exported_name_has_a_reference_entry():
    documented = directives()
    lazy = _assigned(ast.parse((PACKAGE / "__init__.py").read_text()), "_EXPORTS")
    missing = []
    for package, names in package_exports().items():
        for name in names:
            # wingbo's own names load lazily from their modules: documented where they are defined
            where = {f"{package}.{name}"} | ({f"{lazy[name]}.{name}"} if package == "wingbo" else set())
            if not where & documented:
                missing.append(f"{package}.{name}")
    assert not missing, f"exported but not in docs/reference/*.md (add a '::: NAME' line): {missing}"


def test_every_reference_page_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in REFERENCE.glob("*.md"):
        assert f"reference/{page.name}" in nav, page.name
