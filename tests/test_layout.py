"""The code's layout stays readable: no module in src/ or bench/ over 400 lines, no package
with more than 15 modules, and no package importing a layer above it."""

import ast
from pathlib import Path

ROOT = Path(__file__).parent.parent
PACKAGE = ROOT / "src" / "inverse_games"
# Bottom up: a package may import only those before it (`_`-modules at the top are shared).
LAYERS = ["solver", "games", "scenarios", "simulation", "rendering", "perception", "data",
          "inference", "planning", "evaluation", "viz", "cli"]  # fmt: skip


def test_no_file_over_400_lines():
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "bench").rglob("*.py")]
    long = {
        str(f.relative_to(ROOT)): n for f in files if (n := len(f.read_text().splitlines())) > 400
    }
    assert not long, long


def test_no_package_over_15_modules():
    packages = {p.parent for p in PACKAGE.rglob("__init__.py")}
    big = {
        str(p.relative_to(ROOT)): n
        for p in packages
        if (n := len([f for f in p.glob("*.py") if f.name != "__init__.py"])) > 15
    }
    assert not big, big


def _imported_packages(path: Path) -> set[str]:
    """The top-level `inverse_games` packages a module imports (relative or absolute)."""
    parts = path.relative_to(PACKAGE).parts
    found = set()
    tree = ast.parse(path.read_text())
    typing_only = {  # `if TYPE_CHECKING:` imports name a type, they run nothing
        id(n)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for n in ast.walk(block)
    }
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom) or id(node) in typing_only:
            continue
        if node.level == 0:
            name = node.module or ""
            if name.startswith("inverse_games."):
                found.add(name.split(".")[1])
            continue
        base = list(parts[:-1])[: len(parts) - node.level]  # the package the dots reach
        target = [*base, *(node.module or "").split(".")] if node.module else base
        if target and target[0]:
            found.add(target[0])
    return found


def test_no_package_imports_a_layer_above_it():
    upward = []
    for layer in LAYERS:
        above = set(LAYERS[LAYERS.index(layer) + 1 :])
        for path in (PACKAGE / layer).rglob("*.py"):
            bad = _imported_packages(path) & above
            if bad:
                upward.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not upward, upward
