"""The notebooks run top to bottom from a fresh kernel (nbclient), each within 2 minutes,
in a subprocess beside the suite (``background``, tests/conftest.py)."""

import os
import sys
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
#: Runs the notebook argv[1] in its folder and writes it, executed, to argv[2]; prints the
#: seconds it took.
EXECUTE = """
import sys, time
import nbformat
from nbclient import NotebookClient
nb = nbformat.read(sys.argv[1], as_version=4)
began = time.perf_counter()
NotebookClient(nb, timeout=120, kernel_name="python3",
               resources={"metadata": {"path": sys.argv[3]}}).execute()
print(time.perf_counter() - began)
nbformat.write(nb, sys.argv[2])
"""


def _executed(workdir: Path, name: str) -> tuple[list[str], dict[str, str]]:
    return [sys.executable, "-c", EXECUTE, str(NOTEBOOKS / name), str(workdir / name),
            str(NOTEBOOKS)], dict(os.environ)


@pytest.mark.background(command=_executed)
@pytest.mark.parametrize("name", ["lambda_sensitivity.ipynb", "convergence.ipynb"])
def test_notebook_runs(background, name):
    run = background(900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert float(run.stdout.split()[-1]) < 120
    nb = nbformat.read(run.workdir / name, as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any(o.get("output_type") in ("display_data", "execute_result") for o in outputs)
