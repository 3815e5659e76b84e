"""Imports point one way (README "Layout"): a module imports imjax modules of its own layer or of the layers
below it, never above (read from the source, nothing imported)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "imjax"
LAYERS = ["config", "core", "robots", "envs", "systems", "engine", "kernels", "analysis", "experiments", "bench", "cli"]


def layer_of(module: str) -> int:
    parts = module.split(".")
    if parts[0] != "imjax" or len(parts) == 1:
        return -1  # imjax itself (its version) sits below everything
    return LAYERS.index(parts[1])


def imports_of(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno
            for alias in node.names:  # "from imjax import config"
                if node.module == "imjax":
                    yield f"imjax.{alias.name}", node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno


def test_no_module_imports_a_higher_layer():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        own = ".".join(rel.parts).removesuffix(".__init__")
        if own in ("imjax", "imjax.__main__"):
            continue
        for module, line in imports_of(path):
            if module.startswith("imjax") and layer_of(module) > layer_of(own):
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {module}")
    assert not wrong, "\n".join(wrong)
