"""Sphinx configuration of the sb3-difffp documentation: ``sphinx-build -W -b html docs docs/_build/html``."""

import argparse
import sys
from pathlib import Path

from docutils import nodes
from sphinx.util.docutils import SphinxDirective

ROOT = Path(__file__).resolve().parent.parent
# The checkout's package, whether or not it is installed.
sys.path.insert(0, str(ROOT))

import sb3_difffp  # noqa: E402

project = "sb3-difffp"
author = "the sb3-difffp authors"
copyright = "2026, the sb3-difffp authors"
release = sb3_difffp.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

# The docstrings are reST with ``:param x:`` lines, as SB3's; the signatures carry the types.
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": True}
# SB3's and torch's classes are documented on their own sites: their names in signatures are not resolved here.
nitpicky = False
# benchmarks/RESULTS.md, included as the Results page, skips heading levels in places; every other warning fails -W.
suppress_warnings = ["myst.header"]

html_theme = "sphinx_rtd_theme"
html_title = f"sb3-difffp {release}"
html_static_path: list[str] = []


class CommandHelp(SphinxDirective):
    """
    ``{command-help} VERB``: the help of ``sb3-difffp VERB`` (no argument: of ``sb3-difffp`` itself), as the command
    prints it, so that the page never disagrees with the installed command.
    """

    optional_arguments = 1

    def run(self) -> list[nodes.Node]:
        from sb3_difffp.cli import build_parser

        parser = build_parser()
        if self.arguments:
            verbs = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
            if self.arguments[0] not in verbs.choices:
                raise self.error(f"sb3-difffp has no verb {self.arguments[0]!r}: {sorted(verbs.choices)}")
            parser = verbs.choices[self.arguments[0]]
        text = parser.format_help().rstrip()
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


class SettingsTable(SphinxDirective):
    """
    ``{settings-table}``: the settings a config holds, as a table of key, default and what it is, from their one
    declaration (``FPSettings``), so that the page never disagrees with the package.
    """

    def run(self) -> list[nodes.Node]:
        import dataclasses

        from sb3_difffp.fictitious_play.settings import FPSettings

        def shown(value: object) -> str:
            return "`null`" if value is None else f"`{str(value).lower() if isinstance(value, bool) else value}`"

        rows = ["| key | default | what it is | option of `sb3-difffp fp` |", "|---|---|---|---|"]
        for item in dataclasses.fields(FPSettings):
            if item.metadata["config"]:
                option = f"`--{item.name.replace('_', '-')}`" if item.metadata["cli"] else ""
                rows.append(f"| `{item.name}` | {shown(item.default)} | {item.metadata['help']} | {option} |")
        return self.parse_text_to_nodes("\n".join(rows))


def setup(app):
    app.add_directive("command-help", CommandHelp)
    app.add_directive("settings-table", SettingsTable)
    return {"parallel_read_safe": True}
