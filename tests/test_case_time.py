"""The ``[time]`` table of case files (granular_fluidity.workflows.case_time): a mesh cell's
flow in time from a case file, its drives per tag as piecewise-linear tables, its saved
times, a start from the steady flow, and every bad value an InputError in TOML terms."""

import json
import textwrap

import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.cli.main import main
from granular_fluidity.workflows.case_file import case_from_dict, load_case, normalize_case
from granular_fluidity.workflows.case_run import run_case
from granular_fluidity.workflows.case_time import PiecewiseLinear

pytest.importorskip("gmsh")

# a small planar channel at h = d: its two moving tags are floor_moving and wall_moving
CHANNEL = """
[mesh]
shape = "channel"
H = 0.01
width = 0.02
V = 0.001
h = 0.0022

[material]
d = 0.0022

[solve]
form = "dynamic2014"
element = "P1"

[output]
files = ["json"]
"""


def _case(tmp_path, text, name):
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(CHANNEL + text))
    return p


def test_piecewise_linear():
    f = PiecewiseLinear([(0.0, 0.0), (1.0, 2.0), (3.0, 2.0)])
    assert [f(t) for t in (-1.0, 0.0, 0.25, 2.0, 9.0)] == [0.0, 0.0, 0.5, 2.0, 2.0]


def test_drives_per_tag_from_a_case_file(tmp_path, capsys):
    """The moving wall held at 0 by its drive table and the moving floor ramped over 2 ms are
    the channel whose moving wall is fixed ([boundaries]) under the same ramp for all: the
    same saved times and states to 1e-10 (rounding through the Newton solves; a wrong factor
    on one tag changes v/V by the size of the flow), through ``granular-fluidity run``."""
    timing = """
    [time]
    t_end = 0.004
    save_every = 0.001
    """
    per_tag = _case(
        tmp_path,
        timing
        + """
    [time.drive]
    floor_moving = [[0.0, 0.0], [0.002, 1.0]]
    wall_moving = [[0.0, 0.0]]
    """,
        "per_tag",
    )
    fixed = _case(
        tmp_path,
        timing
        + """
    [time.drive]
    all = [[0.0, 0.0], [0.002, 1.0]]
    [boundaries]
    wall_moving = {rough = 0.0}
    """,
        "fixed",
    )
    assert main(["run", str(per_tag), "--quiet"]) == 0
    assert "flow in time" in capsys.readouterr().out
    assert main(["run", str(fixed), "--quiet"]) == 0
    a = json.loads((tmp_path / "out" / "per_tag.json").read_text())
    b = json.loads((tmp_path / "out" / "fixed.json").read_text())
    assert a["t_s"] == b["t_s"] == pytest.approx([0.0, 0.001, 0.002, 0.003, 0.004], abs=1e-15)
    assert np.max(np.abs(np.subtract(a["u"], b["u"]))) < 1e-10
    assert np.max(np.abs(np.subtract(a["s"], b["s"]))) < 1e-10
    assert a["success"] and a["case"]["time"]["t_end"] == 0.004 and "kinetic_energy_J" in a
    # the cell's own rates (the wall moving too) are another flow
    own = run_case(load_case(_case(tmp_path, timing, "own")))[1]
    assert np.max(np.abs(np.subtract(own["u"], a["u"]))) > 0.1


def test_start_from_the_steady_flow_and_stop(tmp_path):
    """``start = "steady"`` and every rate brought to 0 over 1 ms: the kinetic energy of the
    steady flow falls by many decades within 30 ms."""
    case = load_case(
        _case(
            tmp_path,
            """
    [time]
    t_end = 0.03
    start = "steady"
    [time.drive]
    all = [[0.0, 1.0], [0.001, 0.0]]
    """,
            "stop",
        )
    )
    tr, summary, written = run_case(case)
    ke = np.array(summary["kinetic_energy_J"])
    assert tr.success and ke[0] > 0 and ke[-1] < 1e-8 * ke[0]
    assert [p.name for p in written] == ["stop.json", "stop.npz"]  # the states with the json


def test_normalized_time_table():
    data = {
        "mesh": {"shape": "channel", "H": 0.01, "width": 0.02, "V": 0.001, "h": 0.0022},
        "material": {"d": 0.0022},
        "solve": {"form": "dynamic2014"},
        "time": {"t_end": 1, "save_times": [0.5, 1.0], "u_tol": 1e-5, "drive": {"all": [[0, 1]]}},
    }
    assert normalize_case(data)["time"] == {
        "t_end": 1.0,
        "until_steady": False,
        "save_times": [0.5, 1.0],
        "start": "rest",
        "u_tol": 1e-5,
        "drive": {"all": [[0.0, 1.0]]},
    }
    with pytest.raises(InputError, match=r"\[time\]: not used here"):
        case_from_dict(data, writes=False)


@pytest.mark.parametrize(
    "table, match",
    [
        ("[time]\nsave_every = 0.1", r"\[time\] t_end: the end time t_end \(s\) is required"),
        ("[time]\nt_end = 0", r"\[time\] t_end: must be > 0 \(s\), got 0"),
        ("[time]\nt_end = 1\nspeed = 2", r"\[time\] speed: unknown key; the keys of \[time\]"),
        ("[time]\nt_end = 1\nu_tol = -1", r"\[time\] u_tol: u_tol must be"),
        ('[time]\nt_end = 1\nstart = "moving"', r"\[time\] start: must be \"rest\" or"),
        ("[time]\nt_end = 1\nuntil_steady = 1", r"\[time\] until_steady: must be true or false"),
        (
            "[time]\nt_end = 1\nsave_every = 0.5\nsave_times = [1.0]",
            r"\[time\] save_every: give save_every or save_times",
        ),
        ("[time]\nt_end = 1\nsave_times = [0.5, 2.0]", r"\[time\] save_times: must increase"),
        (
            "[time]\nt_end = 1\n[time.drive]\nlid = [[0, 1]]",
            r"\[time.drive\] lid: unknown key; the keys of \[time.drive\] are all, "
            r"floor_fixed, floor_moving, wall_fixed, wall_moving",
        ),
        (
            "[time]\nt_end = 1\n[time.drive]\nall = [0, 1]",
            r"\[time.drive\] all: must be a list of \[t, factor\] pairs",
        ),
        (
            "[time]\nt_end = 1\n[time.drive]\nall = [[0, 1], [0, 2]]",
            r"\[time.drive\] all: the times must increase",
        ),
        (
            "[time]\nt_end = 1\n[time.drive]\nall = [[0, 1]]\nwall_moving = [[0, 1]]",
            r"\[time.drive\] all: give all or tables per tag",
        ),
        (
            "[time]\nt_end = 1\n[time.drive]\nall = [[0, nan]]",
            r"\[time.drive\] all: must be finite",
        ),
    ],
)
def test_bad_time_tables(tmp_path, table, match):
    with pytest.raises(InputError, match=match):
        load_case(_case(tmp_path, table, "bad"))


def test_a_flow_in_time_needs_the_dynamic_form(tmp_path):
    text = CHANNEL.replace('form = "dynamic2014"', 'form = "pnas2013"') + "[time]\nt_end = 1\n"
    (tmp_path / "c.toml").write_text(textwrap.dedent(text))
    with pytest.raises(InputError, match=r"\[solve\] form: a flow in time \(\[time\]\) needs"):
        load_case(tmp_path / "c.toml")


def test_a_time_case_writes_the_series_the_archive_and_the_figures(tmp_path):
    """With every kind of output, a case with ``[time]`` writes its summary, the NPZ archive
    of the saved states (the JSON's data), the VTU series with its .pvd index (one file per
    saved time, read back here) and the figures: the last state's fields, the torque in time
    and the profiles in time."""
    import xml.etree.ElementTree as ET

    import meshio

    text = CHANNEL.replace('files = ["json"]', 'files = ["json", "vtu", "png"]')
    p = tmp_path / "series.toml"
    p.write_text(text + "\n[time]\nt_end = 0.004\nsave_times = [0.002, 0.004]\n")
    tr, _, written = run_case(load_case(p))
    names = sorted(w.name for w in written)
    files = ["json", "npz", "pvd", "png"]
    assert names == sorted(
        [*(f"series.{f}" for f in files), "series_torque.png", "series_profiles.png"]
    )
    where = written[0].parent
    data = np.load(where / "series.npz")
    np.testing.assert_array_equal(data["t"], tr.t)
    np.testing.assert_array_equal(data["s"], tr.s)
    sets = ET.parse(where / "series.pvd").getroot().iter("DataSet")
    times = [(float(d.get("timestep")), d.get("file")) for d in sets]
    assert [t for t, _ in times] == tr.t.tolist()
    last = meshio.read(where / times[-1][1])
    np.testing.assert_allclose(last.point_data["s"], tr.s[-1], rtol=0, atol=1e-12)
