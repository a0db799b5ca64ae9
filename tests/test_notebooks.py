"""The tutorial notebooks run from top to bottom and draw their plots, in fast mode (tiny budgets, the same code)."""

import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
kernelspec = pytest.importorskip("jupyter_client.kernelspec")

NOTEBOOKS_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
KERNEL = "python3"
# Per cell: fast mode takes seconds, the margin is for a loaded machine.
CELL_TIMEOUT = 600


def test_notebooks_exist():
    assert NOTEBOOKS, f"no notebooks found in {NOTEBOOKS_DIR}"


def test_kernel_is_this_python():
    """The notebooks must run in the interpreter of the tests, where sb3_difffp and its extras are installed."""
    try:
        spec = kernelspec.KernelSpecManager().get_kernel_spec(KERNEL)
    except kernelspec.NoSuchKernel:
        pytest.fail(f"No {KERNEL!r} Jupyter kernel: install ipykernel (the test extra) into this environment.")
    # jupyter_client starts a kernelspec whose command is plain "python" with sys.executable.
    command = spec.argv[0]
    placeholders = {"python", f"python{sys.version_info[0]}", f"python{sys.version_info[0]}.{sys.version_info[1]}"}
    assert command in placeholders or Path(command).resolve() == Path(sys.executable).resolve(), (
        f"The {KERNEL!r} kernel ({spec.resource_dir}) runs {command}, not this interpreter ({sys.executable}): "
        "install ipykernel into this environment, or remove the other kernelspec."
    )


def image_outputs(notebook) -> int:
    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    return sum("image/png" in output.get("data", {}) for output in outputs)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_DIFFFP_FAST", "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the notebooks' fast-mode run folders come from tempfile
    monkeypatch.delenv("MPLBACKEND", raising=False)  # plots are drawn inline
    notebook = nbformat.read(path, as_version=4)
    # The notebooks are committed with the outputs of a run for a reader; the test runs them afresh.
    for cell in notebook.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    client = nbclient.NotebookClient(
        notebook, timeout=CELL_TIMEOUT, kernel_name=KERNEL, resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and its traceback, if a cell fails
    assert image_outputs(notebook) >= 1, f"{path.name} drew no inline image"
