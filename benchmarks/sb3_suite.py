"""Stable-Baselines3's own test suite, run with DiffusionQL and QSM wherever it runs TD3.

The suite ships in SB3's source distribution. This script unpacks it (``pip download --no-binary``, or ``--sdist``),
copies its ``tests/`` folder, and adds ``DiffusionQL, QSM`` beside ``TD3`` in every list or set literal that names
TD3 (the parametrisations ``[SAC, TD3]``, ``MODEL_LIST``, the checks ``model_class in {SAC, TD3}`` that choose a
continuous environment) and after TD3's entry of a dict by class (ours get its value). It leaves the
``model_class == TD3`` branches alone (they test TD3's own internals), runs pytest on the files it changed, and writes
the outcome of every test id that runs one of our classes to ``--out`` (JSON), with counts.

    python benchmarks/sb3_suite.py                          # SB3 2.9.2, results in benchmarks/logs/sb3_suite.json
    python benchmarks/sb3_suite.py --files test_her.py test_dict_env.py -- -x   # some files, extra pytest arguments
"""

import json
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import harness

SB3_VERSION = "2.9.2"
OURS = ("DiffusionQL", "QSM")
DEFAULT_OUT = harness.LOGS / "sb3_suite.json"
IMPORT = "from sb3_difffp import DiffusionQL, QSM  # added by benchmarks/sb3_suite.py\n"

# A list or set literal on one line that names TD3, and a line of a multi-line literal that is TD3 (or TD3's entry) alone.
_LITERAL = re.compile(r"[\[{][^\[\]{}]*\bTD3\b[^\[\]{}]*[\]}]")
_ALONE = re.compile(r"^(\s*)TD3(:\s*[^,]+)?,\s*$")


def add_our_classes(source: str) -> tuple[str, int]:
    """``source`` with ``DiffusionQL, QSM`` after TD3 in each literal that names it; and how many literals changed."""
    changed = 0

    def extend(match: re.Match) -> str:
        nonlocal changed
        changed += 1
        literal = match.group(0)
        entry = re.search(r"\bTD3\s*:\s*([^,}]+)", literal)
        if entry:  # a dict by class ({SAC: 400, TD3: 400}): our classes get TD3's value
            value = entry.group(1).strip()
            return literal.replace(entry.group(0), f"TD3: {value}, DiffusionQL: {value}, QSM: {value}", 1)
        return re.sub(r"\bTD3\b", "TD3, DiffusionQL, QSM", literal, count=1)

    lines = []
    for line in source.splitlines(keepends=True):
        if line.lstrip().startswith(("import ", "from ")):
            lines.append(line)
            continue
        alone = _ALONE.match(line)
        if alone:  # "TD3," or "TD3: value," on a line of its own
            changed += 1
            indent, value = alone.group(1), alone.group(2)
            entries = [f"{cls}{value}" for cls in ("TD3", *OURS)] if value else ["TD3", *OURS]
            lines.append(indent + ", ".join(entries) + ",\n")
            continue
        lines.append(_LITERAL.sub(extend, line))
    return "".join(lines), changed


def unpack_sdist(sdist: Path | None, workdir: Path) -> Path:
    """The ``tests`` folder of SB3's source distribution (downloaded with pip when ``sdist`` is None)."""
    if sdist is None:
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:", "-d", str(workdir),
             f"stable-baselines3=={SB3_VERSION}"],
            check=True,
        )  # fmt: skip
        sdist = next(workdir.glob("stable_baselines3-*.tar.gz"))
    with tarfile.open(sdist) as archive:
        archive.extractall(workdir, filter="data")
    return next(workdir.glob("stable_baselines3-*/tests"))


def outcomes(junit: Path) -> dict[str, str]:
    """Test id -> passed / failed / skipped, from pytest's JUnit XML."""
    result = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        name = f"{case.get('classname', '').rsplit('.', 1)[-1]}.py::{case.get('name')}"
        if case.find("failure") is not None or case.find("error") is not None:
            result[name] = "failed"
        elif case.find("skipped") is not None:
            result[name] = "skipped"
        else:
            result[name] = "passed"
    return result


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--sdist", type=Path, default=None, help="SB3's .tar.gz (default: pip download it)")
    parser.add_argument("--files", nargs="*", default=None, help="only these test files (default: every one naming TD3)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("pytest_args", nargs="*", help="further pytest arguments (after --)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        original = unpack_sdist(args.sdist, workdir)
        tests = workdir / "suite"
        shutil.copytree(original, tests)
        selected = []
        for path in sorted(tests.glob("test_*.py")):
            source, changed = add_our_classes(path.read_text())
            if changed and (args.files is None or path.name in args.files):
                path.write_text(IMPORT + source)
                selected.append(path.name)
        junit = workdir / "junit.xml"
        command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", *selected]
        subprocess.run(command + args.pytest_args, cwd=tests)
        results = outcomes(junit)

    ours = {name: outcome for name, outcome in results.items() if any(cls in name for cls in OURS)}
    counts = {cls: {k: sum(1 for n, o in ours.items() if cls in n and o == k) for k in ("passed", "failed", "skipped")}
              for cls in OURS}  # fmt: skip
    record = {
        "stable_baselines3": SB3_VERSION,
        "files": selected,
        "counts": counts,
        "all_tests": {k: sum(1 for o in results.values() if o == k) for k in ("passed", "failed", "skipped")},
        "failed": sorted(name for name, outcome in ours.items() if outcome == "failed"),
        "skipped": sorted(name for name, outcome in ours.items() if outcome == "skipped"),
        "outcomes": ours,
    }
    harness.write_record(args.out, record, newline=True)
    print(json.dumps({k: record[k] for k in ("counts", "all_tests", "failed")}, indent=2))


if __name__ == "__main__":
    main()
