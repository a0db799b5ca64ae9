"""The results tables of ``sb3-difffp tournament`` and ``sb3-difffp exploitability``, printed and written."""

from pathlib import Path

from sb3_difffp.common.io import write_atomically


def _print_table(markdown: str, csv: str, out: str | None, name: str, caption: str | None = None) -> None:
    """
    Print a results table, after ``caption`` (one line that says what its numbers are) if given, and write it as
    ``name``.md and ``name``.csv into ``out`` if given.
    """
    if caption is not None:
        print(caption)
    print(markdown, end="")
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        write_atomically(folder / f"{name}.md", markdown.encode())
        write_atomically(folder / f"{name}.csv", csv.encode())
        print(f"written to {folder / f'{name}.md'} and {folder / f'{name}.csv'}")
