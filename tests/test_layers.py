"""The package's layers: each part imports only the parts below it (docs/design.md)."""

import ast
from pathlib import Path

import pytest

import sb3_difffp

PACKAGE = Path(sb3_difffp.__file__).resolve().parent
PARTS = {path.stem if path.is_file() else path.name for path in PACKAGE.iterdir() if not path.name.startswith("_")}
# Python modules and packages only (zoo_configs holds data).
PARTS = {part for part in PARTS if (PACKAGE / part / "__init__.py").is_file() or (PACKAGE / f"{part}.py").is_file()}

# What each part may import from the package. The environments know nothing of fictitious play and fictitious play
# nothing of the learners' own modules (it takes any SB3 off-policy class); the experiments, the zoo and the CLI are
# the top. The run folder (store) sits just above common: it knows no learner, no game and no weighting rule.
ALLOWED: dict[str, set[str]] = {
    "common": set(),
    "diffusion_ql": {"common"},
    "qsm": {"common"},
    "algorithms": {"common", "diffusion_ql", "qsm"},
    "envs": {"common"},
    "store": {"common"},
    "fictitious_play": {"common", "store"},
    "registration": {"common", "envs", "fictitious_play"},
    "experiments": {"algorithms", "common", "envs", "fictitious_play", "registration", "store"},
    "zoo": {"algorithms", "common", "registration"},
    "cli": {"algorithms", "common", "experiments", "fictitious_play", "store"},
}


def part_of(module: str) -> str | None:
    """The part of the package a module name belongs to (None for the package itself)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def imported_parts(path: Path) -> set[str]:
    """The parts of the package a file imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # from sb3_difffp import zoo names a part; from sb3_difffp import DiffusionQL the package itself
            modules = [f"{node.module}.{alias.name}" for alias in node.names] if node.module == "sb3_difffp" else [node.module]
        else:
            continue
        for module in modules:
            if module.startswith("sb3_difffp."):
                part = part_of(module)
                found.add(part if part in PARTS else "sb3_difffp")
    return found


def test_every_part_has_a_rule():
    assert set(ALLOWED) == PARTS


@pytest.mark.parametrize("part", sorted(ALLOWED))
def test_imports_point_down(part):
    root = PACKAGE / part
    files = sorted(root.rglob("*.py")) if root.is_dir() else [PACKAGE / f"{part}.py"]
    for path in files:
        above = imported_parts(path) - ALLOWED[part] - {part}
        assert not above, f"{path.relative_to(PACKAGE.parent)} imports {sorted(above)}"


def test_the_check_sees_imports():
    assert imported_parts(PACKAGE / "registration.py") >= {"envs", "fictitious_play"}
