"""The layer rule of docs/architecture.md, checked on every import of the source tree."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "visnav"
FRONT_ONLY = {"sim"}  # imported only by the front (experiments, cli)
FRONT = {"experiments", "cli"}


def layer_table(doc: Path) -> dict[str, int]:
    """Package -> rank, from the table of the architecture document."""
    ranks = {}
    for rank, pkgs in re.findall(r"^\| (\d+) \| ([a-z_, ]+) \|", doc.read_text(), flags=re.M):
        for p in pkgs.split(","):
            ranks[p.strip()] = int(rank)
    return ranks


def _imports(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out += [(n.lineno, a.name) for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            out.append((n.lineno, n.module))
    return out


def layer_violations(src: Path, ranks: dict[str, int]) -> list[str]:
    """Every import of ``src`` (the visnav package folder) that breaks the rule."""
    bad = []
    for f in sorted(src.rglob("*.py")):
        rel = f.relative_to(src).parts
        if len(rel) == 1 and rel[0] == "__init__.py":
            continue  # the package root: lazy re-exports only
        pkg = rel[0].removesuffix(".py")
        if pkg not in ranks:
            bad.append(f"{f.relative_to(src)}: package {pkg!r} is not in the layer table")
            continue
        for line, mod in _imports(ast.parse(f.read_text())):
            parts = mod.split(".")
            if parts[0] != "visnav" or len(parts) == 1:
                continue
            dep = parts[1]
            if dep == pkg:
                continue
            where = f"{f.relative_to(src)}:{line} imports visnav.{dep}"
            if dep not in ranks:
                bad.append(f"{where}, which is not in the layer table")
            elif dep in FRONT_ONLY and pkg not in FRONT:
                bad.append(f"{where}: only {', '.join(sorted(FRONT))} may import it")
            elif ranks[dep] >= ranks[pkg]:
                bad.append(f"{where} (rank {ranks[dep]} from rank {ranks[pkg]})")
    return bad


def test_the_source_tree_keeps_the_layer_rule():
    ranks = layer_table(ROOT / "docs" / "architecture.md")
    assert {"geometry", "memory", "localization", "planning", "navigation", "sim", "cli"} <= set(ranks)
    assert layer_violations(SRC, ranks) == []


def test_a_planted_violation_is_found(tmp_path):
    import shutil

    ranks = layer_table(ROOT / "docs" / "architecture.md")
    tree = tmp_path / "visnav"
    shutil.copytree(SRC, tree, ignore=shutil.ignore_patterns("__pycache__"))
    (tree / "geometry" / "planted.py").write_text("from visnav.memory.experience import VisualExperience\n")
    (tree / "navigation" / "planted.py").write_text("import visnav.sim.oracle\n")
    found = layer_violations(tree, ranks)
    assert len(found) == 2
    assert "geometry/planted.py:1 imports visnav.memory (rank 5 from rank 1)" in found[0]
    assert "navigation/planted.py:1 imports visnav.sim: only cli, experiments may import it" in found[1]
