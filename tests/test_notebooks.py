"""Every notebook under notebooks/ runs top to bottom with nbclient at reduced resolution
(GF_NOTEBOOK_QUICK=1 and a coarse GF_NOTEBOOK_H_OVER_D), raises no error, and saves its
figures; the stored notebooks carry no outputs.

Needs nbclient, nbformat and ipykernel (the test extra). About a minute in all: most of it
is the Fig. 3 deep cells, run at h = 2 d.
"""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))

#: element size in grain diameters per notebook in this test (default 1.0); the deep cells of
#: Fig. 3 are the paper's most expensive, so they run coarser
H_OVER_D = {"fig3_deep_split_bottom.ipynb": "2.0"}

#: the figures each notebook saves into GF_NOTEBOOK_OUT
FIGURES = {
    "fig1_split_bottom_flows.ipynb": ["fig1BC_omega_rz.png", "fig1D_surface_flows.png"],
    "fig2_shallow_scaling.ipynb": ["fig2A_collapse.png", "fig2B_width.png"],
    "fig3_deep_split_bottom.ipynb": ["fig3ABC_omega_rz.png", "fig3D_omega_p.png"],
    "fig4_annular_and_linear_shear.ipynb": ["fig4_shear_profiles.png"],
    "custom_cells.ipynb": ["custom_disk.png", "custom_cone.png", "custom_channel.png"],
    "transient_split_bottom.ipynb": [
        "transient_band.png",
        "transient_torque.png",
        "transient_stop.png",
    ],
    "calibrate.ipynb": [
        "calibrate_misfit.png",
        "calibrate_profiles.png",
        "calibrate_profiles_A_mu_s.png",
    ],
    "inclines.ipynb": ["inclines_h_stop.png", "inclines_flow_rule.png"],
}


def test_the_four_figure_notebooks_exist():
    assert {p.name for p in NOTEBOOKS} >= set(FIGURES)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    out = tmp_path / "figures"
    monkeypatch.setenv("GF_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("GF_NOTEBOOK_H_OVER_D", H_OVER_D.get(path.name, "1.0"))
    monkeypatch.setenv("GF_NOTEBOOK_OUT", str(out))
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(NB_DIR)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    text = "".join(
        o.get("text", "")
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if o.output_type == "stream" and o.name == "stdout"
    )
    assert "quick = True" in text  # the environment reached the kernel
    assert "Traceback" not in text and "NOT CONVERGED" not in text
    images = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    ]
    assert images, "no figure was displayed"
    for name in FIGURES.get(path.name, []):
        f = out / name
        assert f.exists() and f.stat().st_size > 1000, name
