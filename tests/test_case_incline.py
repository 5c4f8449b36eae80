"""Chutes in case files (workflows/case_incline.py): ``[mesh] shape = "chute"`` and
``[solve] theta`` (radians) run through ``granular-fluidity run`` and give solve_chute's flow;
bad values are InputErrors in TOML terms. The chute needs no gmsh."""

import json
import math
import textwrap

import pytest

from granular_fluidity import InputError
from granular_fluidity.cli.main import main
from granular_fluidity.flows.chute import solve_chute
from granular_fluidity.workflows.case_file import case_from_dict, load_case, normalize_case

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
D = 1e-3
THETA = math.radians(24.0)

CHUTE = f"""
[mesh]
shape = "chute"
width = 0.004
depth = 0.002
walls = "rough"
h = 0.0005

[material]
d = 0.001

[solve]
theta = {THETA!r}

[output]
directory = "results"
points = [[0.002, 0.002], [0.001, 0.002]]
"""


def test_a_chute_case_runs_and_is_solve_chutes_flow(tmp_path, capsys) -> None:
    path = tmp_path / "chute.toml"
    path.write_text(textwrap.dedent(CHUTE))
    assert main(["run", str(path), "--quiet"]) == 0, capsys.readouterr().out
    res = tmp_path / "results"
    summary = json.loads((res / "chute.json").read_text())
    assert summary["converged"] is True and summary["mesh"]["shape"] == "chute"
    assert summary["theta_rad"] == THETA and summary["kind"] == "planar"
    ref = solve_chute(THETA, 4 * D, 2 * D, D, walls="rough", h=D / 2)
    for p in summary["points"]:
        # the same discretization and solve: equal to round-off of the Newton iteration
        assert abs(p["omega"] - ref.value_at("omega", p["r_m"], p["z_m"])) < 1e-9
    assert summary["points"][0]["omega"] > summary["points"][1]["omega"] > 0.0
    assert (res / "chute.png").read_bytes().startswith(PNG_MAGIC)
    assert (res / "chute.vtu").exists()
    # a slope makes the flow: without theta this cell has no drive at all
    assert normalize_case(_tables())["solve"]["theta"] == THETA


def _tables(**changes: dict) -> dict:
    t = {
        "mesh": {"shape": "chute", "width": 0.004, "depth": 0.002, "walls": "rough"},
        "material": {"d": 0.001},
        "solve": {"theta": THETA},
    }
    for sec, vals in changes.items():
        t[sec] = {**t[sec], **vals}
    return t


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"solve": {"theta": 24.0}}, r"\[solve\] theta: must be in \(0, 1.5708\) rad.*got 24.0"),
        ({"solve": {"theta": 0.0}}, r"\[solve\] theta: must be in \(0, 1.5708\) rad"),
        ({"solve": {"theta": -0.1}}, r"\[solve\] theta: must be in"),
        ({"solve": {"theta": "steep"}}, r"\[solve\] theta"),
        ({"mesh": {"walls": "sticky"}}, r'walls: must be "rough" or "smooth", got "sticky"'),
        ({"mesh": {"width": 0.0}}, r"\[mesh\] width: must be > 0 \(m\), got 0.0"),
        ({"mesh": {"depth": -0.002}}, r"\[mesh\] depth: must be > 0 \(m\), got -0.002"),
        ({"time": {"t_end": 0.01}}, r"\[solve\] theta: a flow in time on a slope"),
    ],
)
def test_bad_chute_cases_in_toml_terms(changes, match) -> None:
    tables = _tables(**{k: v for k, v in changes.items() if k != "time"})
    if "time" in changes:
        tables["time"] = changes["time"]
    with pytest.raises(InputError, match=match):
        case_from_dict(tables)


def test_theta_needs_a_planar_cell(tmp_path) -> None:
    pytest.importorskip("gmsh")
    tables = {
        "mesh": {"shape": "split_bottom", "H": 0.01, "Rs": 0.085, "Ro": 0.105, "h": 0.004},
        "material": {"d": 0.002},
        "solve": {"theta": THETA},
    }
    with pytest.raises(InputError, match=r"\[solve\] theta: needs a planar cell"):
        case_from_dict(tables)


def test_a_chute_case_from_a_file_is_the_dict(tmp_path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(textwrap.dedent(CHUTE))
    case = load_case(path)
    assert case.theta == THETA and case.shape == "chute"
    assert case.solve_kwargs()["theta"] == THETA
