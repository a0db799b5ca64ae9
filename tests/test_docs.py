"""
The documentation site builds with warnings as errors, and its examples run as written.

- The build (``sphinx-build -W -b html docs ...``) runs whenever Sphinx, myst-parser and the Read the Docs theme are
  installed (the ``docs`` extra), and is skipped otherwise: a broken reference or a docstring autodoc cannot read
  fails it.
- Every ```python block of a page runs, the page's blocks in order in one namespace (a page builds its example up
  block by block), with the learners' budgets capped as the README's test caps them. A block preceded by a MyST
  comment line ``% test: skip (why)`` is not run; one preceded by ``% test: file NAME`` is written to the file NAME
  (a module the page's code imports, a config its commands read), in the folder the page runs in, which is on the
  Python path; and the ``sb3-difffp`` lines of a shell block preceded by ``% test: run`` are run there, in their
  place among the page's blocks (``export`` lines are what the reader's shell does; nothing else may be in it).
- Every ```yaml block is read as a fictitious-play config (a ``file`` block through the page that runs it).
- Every ``sb3-difffp`` line of a shell block is parsed by the command's own parser, so the docs name no verb or
  option that the command does not have.
"""

import importlib.util
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_difffp.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(path for path in DOCS.rglob("*.md") if "_build" not in path.parts)

# The info string is taken whole, so that MyST directives (```{eval-rst}, ```{command-help} fp) pair up like the rest.
FENCE = re.compile(r"(?:^%\s*test:(?P<tag>[^\n]*)\n)?^```(?P<language>[^\n]*)\n(?P<body>.*?)^```", re.DOTALL | re.MULTILINE)


def blocks(page: Path) -> list[tuple[str, str, str | None, int]]:
    """(language, body, tag or None, line) of every fenced block of a page, in order."""
    text = page.read_text()
    return [
        (
            match.group("language").strip(),
            match.group("body"),
            None if match.group("tag") is None else match.group("tag").strip(),
            text.count("\n", 0, match.start("body")),
        )
        for match in FENCE.finditer(text)
    ]


def page_id(page: Path) -> str:
    return str(page.relative_to(DOCS))


def test_pages_found():
    assert {"index.md", "guide/games.md", "modules/diffusion_ql.md"} <= {page_id(page) for page in PAGES}


@pytest.mark.slow
@pytest.mark.skipif(
    not all(importlib.util.find_spec(name) for name in ("sphinx", "myst_parser", "sphinx_rtd_theme")),
    reason="the docs extra is not installed (pip install -e '.[docs]')",
)
def test_docs_build_with_warnings_as_errors(tmp_path):
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(tmp_path / "html")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f"sphinx-build -W failed:\n{result.stderr[-6000:]}"
    assert (tmp_path / "html" / "modules" / "diffusion_ql.html").exists()
    print(f"docs built in {time.perf_counter() - start:.1f} s")


PYTHON_PAGES = [page for page in PAGES if any(language == "python" for language, *_ in blocks(page))]


def run_shell_block(body: str, where: str) -> None:
    """The ``sb3-difffp`` lines of a block, each through the command's ``main``, which must return 0."""
    from sb3_difffp.cli import main

    for text in body.replace("\\\n", " ").splitlines():
        command = text.split("#")[0].strip()
        if not command or command.startswith("export "):
            continue
        assert command.startswith("sb3-difffp "), f"{where}: a tested shell block runs sb3-difffp only, not {command!r}"
        assert main(shlex.split(command)[1:]) == 0, f"{where}: {command!r} failed"


@pytest.mark.slow
@pytest.mark.parametrize("page", PYTHON_PAGES, ids=[page_id(page) for page in PYTHON_PAGES])
def test_python_blocks_run(page, capped, monkeypatch):
    namespace = {"__name__": "__docs__"}
    monkeypatch.syspath_prepend(str(capped))
    written = []
    try:
        for language, body, tag, line in blocks(page):
            where = f"{page_id(page)}:{line}"
            if tag is not None and tag.startswith("file "):
                name = tag.split()[1]
                (capped / name).write_text(body)
                written.append(Path(name).stem)
            elif tag == "run":
                run_shell_block(body, where)
            elif language == "python" and not (tag is not None and tag.startswith("skip")):
                exec(compile(body, where, "exec"), namespace)
    finally:
        for module in written:  # the next page may write a module of the same name
            sys.modules.pop(module, None)


TRAINS = re.compile(r"\.learn\(|\.score\(|run_experiment\(")


def test_every_example_that_trains_sets_torch_threads():
    """As the README advises: one torch thread, set in the block (README) or earlier on the page (docs: one namespace)."""
    unset = []
    for page in [ROOT / "README.md", *PAGES]:
        threads_set = False
        for language, body, _, line in blocks(page):
            if language != "python":
                continue
            here = "set_num_threads" in body or "OMP_NUM_THREADS" in body
            threads_set = here or (threads_set and page.name != "README.md")
            if TRAINS.search(body) and not threads_set:
                unset.append(f"{page.relative_to(ROOT)}:{line}")
    assert not unset, f"examples that train without torch.set_num_threads: {unset}"


YAML = [
    (page, body, line)
    for page in PAGES
    for language, body, tag, line in blocks(page)
    if language == "yaml" and not (tag or "").startswith("file ")
]


@pytest.mark.parametrize("page, body, line", YAML, ids=[f"{page_id(page)}:{line}" for page, _, line in YAML])
def test_yaml_blocks_are_valid_configs(page, body, line, capped):
    from sb3_difffp.experiments import load_config

    if "mpe_adversary" in body:
        pytest.importorskip("mpe2")
    path = capped / "config.yml"
    path.write_text(body)
    load_config(path)


COMMANDS = [
    (page, command, line)
    for page in PAGES
    for language, body, _, line in blocks(page)
    if language in ("bash", "sh", "")
    for command in (text.split("#")[0].strip() for text in body.replace("\\\n", " ").splitlines())
    if command.startswith("sb3-difffp ")
]


def test_docs_show_the_command():
    assert COMMANDS, "no sb3-difffp command found in the docs' shell blocks"


@pytest.mark.parametrize("page, command, line", COMMANDS, ids=[f"{page_id(page)}:{line}" for page, _, line in COMMANDS])
def test_shell_commands_parse(page, command, line):
    words = shlex.split(command)[1:]
    try:
        build_parser().parse_args(words)
    except SystemExit as error:
        pytest.fail(f"{page_id(page)} line {line}: sb3-difffp refuses {command!r} (exit {error.code})")
