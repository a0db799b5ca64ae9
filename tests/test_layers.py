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
    # The diffusion policy's own room: the learners and the distilled average build on it.
    "diffusion": {"common"},
    "diffusion_ql": {"common", "diffusion"},
    "qsm": {"common", "diffusion"},
    "algorithms": {"common", "diffusion", "diffusion_ql", "qsm", "store"},
    "envs": {"common"},
    "store": {"common"},
    "fictitious_play": {"common", "diffusion", "store"},
    "registration": {"common", "envs", "fictitious_play"},
    "experiments": {"algorithms", "common", "envs", "fictitious_play", "registration", "store"},
    # The zoo reads a hyperparameter file's strings with the experiments' parser (as data), never the other way round.
    "zoo": {"algorithms", "common", "experiments", "registration"},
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


def test_every_file_of_the_package_is_at_most_400_lines():
    long = {
        str(path.relative_to(PACKAGE.parent)): n
        for path in PACKAGE.rglob("*.py")
        if (n := len(path.read_text().splitlines())) > 400
    }
    assert not long, f"split these files, one concept per module: {long}"


LEARNER_MODULES = (
    "sb3_difffp.diffusion_ql",
    "sb3_difffp.qsm",
    "stable_baselines3.sac",
    "stable_baselines3.td3",
    "sb3_contrib",
)


def named_learners(path: Path) -> list[str]:
    """The learner modules a file imports or names in a string (docstrings left out: they may give examples)."""
    tree = ast.parse(path.read_text())
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            names = [node.value]
        else:
            continue
        found += [name for name in names if any(name.startswith(module) for module in LEARNER_MODULES)]
    return found


@pytest.mark.parametrize("part", ["common", "store", "fictitious_play"])
def test_the_lower_parts_name_no_learner(part):
    # The learners' table registers what a run folder may name (sb3_difffp.algorithms); the layers below know none.
    for path in sorted((PACKAGE / part).rglob("*.py")):
        assert not named_learners(path), f"{path.relative_to(PACKAGE.parent)} names {named_learners(path)}"


def test_the_learner_check_sees_names():
    assert named_learners(PACKAGE / "algorithms.py")  # it registers SB3's and sb3-contrib's learners by name
