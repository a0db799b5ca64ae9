"""
The README's code runs as written: every ```python block, every YAML config, and the shell blocks that run the
package, with the learners' budgets capped so that the whole file runs in well under a minute.

A block is preceded by an HTML comment that says how it is tested:

- ``<!-- test: skip (why) -->``: not run (install lines, a fragment, a command that needs a cluster);
- ``<!-- test: COMMAND; COMMAND ... -->`` before a shell block: these commands are run in order, each the block's
  own command (same program and verb) with concrete arguments in place of its placeholders;
- no comment before a ```python block: it runs as it is, in a namespace of its own;
- no comment before a ```yaml block: it is read as a fictitious-play config, which checks every key and builds the
  learners once.

A shell block that names the package must carry a comment, so that a new command is either run or skipped knowingly.
"""

import re
import shlex
from pathlib import Path

import pytest

import sb3_difffp
from sb3_difffp.cli import main as cli_main

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

FENCE = re.compile(r"(?:<!--\s*test:(?P<tag>.*?)-->\s*\n)?```(?P<language>[a-z]*)\n(?P<body>.*?)```", re.DOTALL)


def readme_blocks() -> list[tuple[str, str, str | None, int]]:
    """(language, body, tag or None, line) of every fenced block of the README, in order."""
    text = README.read_text()
    blocks = []
    for match in FENCE.finditer(text):
        tag = match.group("tag")
        blocks.append(
            (
                match.group("language"),
                match.group("body"),
                None if tag is None else tag.strip(),
                text.count("\n", 0, match.start("body")),
            )
        )
    return blocks


BLOCKS = readme_blocks()


def names_package(body: str) -> bool:
    return "sb3-difffp" in body or "sb3_difffp" in body


def head(words: list[str]) -> tuple[str, ...]:
    """The program and its verb: ``sb3-difffp fp``, ``python -m sb3_difffp.zoo train``."""
    return tuple(words[:4] if words[:1] == ["python"] else words[:2])


def block_commands(body: str) -> set[tuple[str, ...]]:
    heads = set()
    for line in body.splitlines():
        for command in line.split("#")[0].split("&&"):
            words = shlex.split(command.replace("[", " ").replace("]", " "))
            if words:
                heads.add(head(words))
    return heads


def test_package_is_this_checkout():
    assert Path(sb3_difffp.__file__).resolve().is_relative_to(ROOT)


def test_every_package_shell_block_is_tagged():
    untagged = [
        line
        for language, body, tag, line in BLOCKS
        if language != "python" and language != "yaml" and names_package(body) and tag is None
    ]
    assert not untagged, f"README.md: shell blocks at lines {untagged} name the package but say nothing of how they are tested"


def test_tagged_commands_are_the_blocks_own():
    for _, body, tag, line in BLOCKS:
        if tag is None or tag.startswith("skip"):
            continue
        for command in tag.split(";"):
            words = shlex.split(command)
            assert head(words) in block_commands(body), f"README.md line {line}: {command!r} is not a command of its block"


PYTHON = [(body, tag, line) for language, body, tag, line in BLOCKS if language == "python"]


@pytest.mark.slow
@pytest.mark.parametrize("body, tag, line", PYTHON, ids=[f"python-line{line}" for _, _, line in PYTHON])
def test_python_block(body, tag, line, capped):
    if tag is not None and tag.startswith("skip"):
        pytest.skip(f"README.md line {line}: {tag}")
    exec(compile(body, f"README.md:{line}", "exec"), {"__name__": "__readme__"})


YAML = [(body, line) for language, body, tag, line in BLOCKS if language == "yaml"]


@pytest.mark.parametrize("body, line", YAML, ids=[f"yaml-line{line}" for _, line in YAML])
def test_yaml_block_is_a_valid_config(body, line, capped):
    from sb3_difffp.experiments import load_config

    path = capped / "config.yml"
    path.write_text(body)
    load_config(path)


def test_the_config_shown_is_the_one_shipped():
    """The README's YAML block is the shipped config it names, key for key: the route shown is the route shipped."""
    import yaml

    (body, line), *_ = YAML
    shipped = ROOT / "zoo_configs" / "fp" / "hide_and_seek.yml"
    assert "zoo_configs/fp/hide_and_seek.yml" in README.read_text()
    assert yaml.safe_load(body) == yaml.safe_load(shipped.read_text()), f"README.md line {line} and {shipped} differ"


SHELL = [
    (body, tag, line)
    for language, body, tag, line in BLOCKS
    if tag is not None and not tag.startswith("skip") and language != "python"
]


def run_command(command: str) -> int:
    words = shlex.split(command)
    if words[0] == "sb3-difffp":
        return cli_main(words[1:])
    if words[:3] == ["python", "-m", "sb3_difffp.zoo"]:
        from sb3_difffp.zoo.__main__ import main as zoo_main

        return zoo_main(words[3:])
    raise AssertionError(f"the README test runs sb3-difffp and python -m sb3_difffp.zoo, not {command!r}")


@pytest.mark.slow
@pytest.mark.parametrize("body, tag, line", SHELL, ids=[f"shell-line{line}" for _, _, line in SHELL])
def test_shell_block(body, tag, line, capped):
    for command in tag.split(";"):
        status = run_command(command.strip())
        assert status in (0, None), f"README.md line {line}: {command.strip()!r} exited with {status}"


def test_plain_install_brings_what_the_readme_runs():
    """`pip install -e .` then `sb3-difffp fp`, `sb3-difffp plot` and `progress_bar=True`: no extra needed."""
    import configparser

    parser = configparser.ConfigParser()
    parser.read(ROOT / "setup.cfg")
    required = {
        re.split(r"[<>=\[; ]", line.strip())[0].lower()
        for line in parser["options"]["install_requires"].splitlines()
        if line.strip()
    }
    assert {"matplotlib", "rich", "tqdm"} <= required, required
