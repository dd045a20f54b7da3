"""The example notebooks run to the end (nbclient, a real kernel)."""

import os
import pathlib

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_to_the_end(path, coopsim_bin, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    os.environ.setdefault("COOPSIM_BIN", coopsim_bin)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, naming the cell, on any failure
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_the_notebooks_are_what_make_notebooks_writes():
    # The notebooks' source is python/examples/make_notebooks.py: an edit of one without
    # the other fails here.
    import importlib.util
    spec = importlib.util.spec_from_file_location("make_notebooks", EXAMPLES / "make_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    import json
    for name, cells in [("pandas_internal_forces.ipynb", mod.PANDAS), ("own_law.ipynb", mod.OWN_LAW)]:
        written = json.loads((EXAMPLES / name).read_text())
        assert written == mod.notebook(cells), name
