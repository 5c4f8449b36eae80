"""Case files (granular_fluidity.workflows.case_file) and ``granular-fluidity run case.toml``: a
named shape and a mesh file end to end through the command line (JSON with the material, VTU with
the tags, PNG), the conditions by tag, every section's options reaching the solve, and every bad
section, key or value an InputError naming them (exit status 2, one line)."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import meshio
import numpy as np
import pytest

from granular_fluidity import GLASS_BEADS, InputError
from granular_fluidity.cli.main import main
from granular_fluidity.workflows.case_file import case_from_dict, load_case, normalize_case
from granular_fluidity.workflows.case_run import case_summary, run_case, solve_case

pytest.importorskip("gmsh")
from _msh import write_disk_msh

from granular_fluidity.cells import shapes

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

CHANNEL = """
[mesh]
shape = "channel"
H = 0.02
width = 0.04
V = 0.001
h = 0.0022

[material]
d = 0.0022
A = 0.5

[solve]
element = "P1"
refine = 1

[solve.options]
max_iter = 60

[output]
directory = "results"
points = [[0.02, 0.02], [0.03, 0.01]]
"""


def _write(tmp_path, text, name="case.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_run_a_shape_through_the_cli(tmp_path, capsys):
    case = _write(tmp_path, CHANNEL, "chan.toml")
    rc = main(["run", str(case), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "shape channel" in out and "force on floor_moving" in out and "R_c =" in out
    res = tmp_path / "results"
    summary = json.loads((res / "chan.json").read_text())
    assert summary["converged"] is True
    assert summary["material"] == {
        **{k: getattr(GLASS_BEADS, k) for k in ("mu_s", "b", "rho_s", "phi", "t0")},
        "A": 0.5,
        "d": 0.0022,
    }
    assert summary["element"] == "P1" and summary["refine"] == 1 and summary["kind"] == "planar"
    assert summary["mesh"]["shape"] == "channel"
    assert summary["mesh"]["conditions"]["floor_moving"] == ["rough", 1.0]
    assert abs(summary["R_c_m"] - 0.02) < 0.05e-3  # the band centred on the split
    assert summary["case"]["material"]["A"] == 0.5  # the case as read
    pts = summary["points"]
    assert len(pts) == 2 and 0.0 < pts[0]["omega"] < 1.0 and pts[0]["g"] > 0
    assert summary["boundary_floor_moving_N_per_m"] > 0
    m = meshio.read(res / "chan.vtu")
    assert "tag:floor_moving" in m.cell_data and "omega" in m.point_data
    assert (res / "chan.png").read_bytes().startswith(PNG_MAGIC)


def test_the_case_reaches_the_solve(tmp_path):
    """A, the options and the guards given in the file are those the solve used: a case with
    A = 0.5 differs from glass beads (A = 0.48) and equals solve_mesh_cell with A = 0.5."""
    from dataclasses import replace

    from granular_fluidity import Guards, solve_mesh_cell

    text = CHANNEL.replace("[output]", "[solve.guards]\nsurcharge = 0.02\n\n[output]")
    case = load_case(_write(tmp_path, text))
    assert case.options.max_iter == 60 and case.guards == Guards(surcharge=0.02)
    assert case.material.A == 0.5 and case.d == 0.0022 and case.refine == 1
    sol, summary, written = run_case(case)
    ref = solve_mesh_cell(
        case.cell,
        0.0022,
        material=replace(GLASS_BEADS, A=0.5),
        refine=1,
        element="P1",
        guards=Guards(surcharge=0.02),
    )
    np.testing.assert_allclose(sol.u, ref.u, atol=1e-10)
    other = solve_mesh_cell(
        case.cell, 0.0022, refine=1, element="P1", guards=Guards(surcharge=0.02)
    )
    assert np.max(np.abs(other.u - sol.u)) > 1e-3
    assert summary["surcharge"] == 0.02
    assert [p.suffix for p in written] == [".json", ".vtu", ".png"]


def test_boundaries_replace_the_shape_conditions(tmp_path):
    case = load_case(
        _write(
            tmp_path,
            """
        [mesh]
        shape = "rod"
        H = 0.02
        h = 0.004
        [boundaries]
        floor = "smooth"
        outer = {rough = 0.5}
        [material]
        d = 0.002
        [output]
        files = ["json"]
        """,
        )
    )
    assert case.cell.conditions["floor"] == ("smooth", None)
    assert case.cell.conditions["outer"] == ("rough", 0.5)
    assert case.cell.conditions["rod"] == ("rough", 1.0)
    assert case.erf_fit is False and case.files == ("json",)


def test_a_mesh_file_case(tmp_path, capsys):
    """A gmsh 2.2 file with physical groups, its conditions in [boundaries]."""
    cell = shapes.disk_split_bottom(0.02, Rs=0.04, Ro=0.06, h=0.004)
    (tmp_path / "mesh").mkdir()
    write_disk_msh(tmp_path / "mesh" / "disk.msh")
    case = _write(
        tmp_path,
        """
        [mesh]
        file = "mesh/disk.msh"
        kind = "axisymmetric"
        rate = 0.16
        [boundaries]
        disk = {rough = 1.0}
        floor = ["rough", 0.0]
        outer = {rough = 0.0}
        top = "free_surface"
        axis = "smooth"
        [material]
        d = 0.0022
        [solve]
        element = "P2"
        [output]
        directory = "o"
        name = "from_file"
        files = ["json", "vtu"]
        """,
    )
    assert main(["run", str(case), "--quiet", "--out", str(tmp_path / "elsewhere")]) == 0
    summary = json.loads((tmp_path / "elsewhere" / "from_file.json").read_text())
    assert summary["element"] == "P2" and summary["mesh"]["shape"] is None
    assert summary["boundary_disk_Nm"] > 0
    assert not (tmp_path / "elsewhere" / "from_file.png").exists()
    # the same as the cell built directly
    from granular_fluidity import solve_mesh_cell

    ref = solve_mesh_cell(cell, 0.0022, element="P2")
    assert summary["boundary_disk_Nm"] == pytest.approx(ref.boundary_torques()["disk"], rel=1e-9)


def test_cli_subprocess_exit_status(tmp_path):
    """Through the real entry point: a bad value is exit status 2 with one line naming the
    section and key; a good case is 0."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    bad = _write(tmp_path, CHANNEL.replace("H = 0.02", "H = -0.02"), "bad.toml")
    p = subprocess.run(
        [sys.executable, "-m", "granular_fluidity.cli", "run", str(bad)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "[mesh] H: H must be in (0, inf) m" in p.stderr
    good = _write(
        tmp_path,
        CHANNEL.replace('directory = "results"', 'directory = "r2"\nfiles = ["json"]'),
        "good.toml",
    )
    p = subprocess.run(
        [sys.executable, "-m", "granular_fluidity.cli", "run", str(good), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "r2" / "good.json").exists()


SHAPE = {"mesh": 'shape = "channel"\nH = 0.02\nh = 0.004', "material": "d = 0.002"}


def _case(**sections):
    """A case file text: SHAPE with sections replaced (None drops one)."""
    secs = {**SHAPE, **sections}
    return "\n".join(f"[{k}]\n{v}\n" for k, v in secs.items() if v is not None)


#: The [mesh] of a mesh-file case, with its required kind and rate.
MSH = 'file = "m.msh"\nkind = "axisymmetric"\nrate = 0.16\n'

BAD = [
    ("not toml = = 1", "is not valid TOML"),
    (_case(extra="a = 1"), r"\[extra\]: unknown section"),
    (_case(mesh=None), r"\[mesh\]: this section is required"),
    (_case(mesh="H = 0.02"), r"\[mesh\]: give either shape"),
    (_case(mesh='shape = "channel"\nfile = "x.msh"'), r"\[mesh\]: give either shape"),
    (
        _case(mesh='shape = "donut"\nH = 0.02'),
        r'\[mesh\] shape: must be "split_bottom", .* got "donut"',
    ),
    (_case(mesh='shape = "channel"\nh = 0.004'), r"\[mesh\] H: shape 'channel' needs H"),
    (
        _case(mesh='shape = "channel"\nH = 0.02\nradius = 1.0'),
        r"\[mesh\] radius: unknown key; the keys of \[mesh\] are H, V, h, quads, walls, width, x_s",
    ),
    (_case(mesh='shape = "channel"\nH = -0.02'), r"\[mesh\] H: H must be in \(0, inf\) m"),
    (_case(mesh='shape = "channel"\nH = "deep"'), r"\[mesh\] H: H must be a real number"),
    (_case(mesh='shape = "channel"\nH = 0.02\nwalls = "wavy"'), r"\[mesh\] walls: walls must"),
    (_case(mesh='shape = "channel"\nH = 0.02\nquads = 1'), r"\[mesh\] quads: quads must be"),
    (_case(mesh='file = "nothere.msh"'), r"\[mesh\] file: no such file"),
    (_case(mesh="file = 3"), r"\[mesh\] file: must be a path"),
    (_case(boundaries='lid = "smooth"'), r"\[boundaries\] lid: shape 'channel' has no tag"),
    (
        _case(boundaries='top = "sticky"'),
        r'^\[boundaries\] top: must be "smooth", "free_surface", \{rough = <rate>\} or '
        r'\{plate = <rate>\}, got "sticky"$',
    ),
    (
        _case(boundaries='top = "rough"'),
        r'^\[boundaries\] top: top = "rough" needs a rate: top = \{rough = <rate>\}$',
    ),
    (_case(boundaries='top = {rough = "fast"}'), r"\[boundaries\] top: must be a number"),
    (_case(boundaries="top = {slip = 1.0}"), r"\[boundaries\] top: must be .* got \{slip = 1.0\}$"),
    (_case(boundaries='top = ["rough"]'), r'\[boundaries\] top: must be .* got \["rough"\]$'),
    (
        _case(boundaries='top = "smooth"'),
        r'^\[boundaries\]: no boundary is "free_surface" or \{plate = <rate>\}: one must be',
    ),
    (_case(material="A = 0.5"), r"\[material\] d: the grain diameter d \(m\) is required"),
    (_case(material="d = 0.002\nmu = 0.4"), r"\[material\] mu: unknown key"),
    (_case(material="d = 0.002\nmu_s = 12.0"), r"\[material\] mu_s: mu_s must be in \(0, 10\)"),
    (_case(material="d = -0.002"), r"\[material\] d: d must be in \(0, inf\) m"),
    (_case(material="d = 0.002\nphi = true"), r"\[material\] phi: must be a number"),
    (
        _case(solve='form = "pnas"'),
        r'^\[solve\] form: must be "pnas2013" or "dynamic2014", got "pnas"$',
    ),
    (
        _case(solve='element = "Q1"'),
        r'\[solve\] element: must be "P1" or "P2" on this MeshTri1 mesh, got "Q1"',
    ),
    (_case(solve="refine = 9"), r"\[solve\] refine: must be an integer in \[0, 8\]"),
    (_case(solve="refine = 1.5"), r"\[solve\] refine: must be an integer"),
    (_case(solve="G = 0"), r"\[solve\] G: must be > 0 \(m/s\^2\), got 0.0"),
    (_case(solve="tolerance = 1"), r"\[solve\] tolerance: unknown key"),
    (_case(solve="[solve.options]\nmaxiter = 3"), r"\[solve.options\] maxiter: unknown key"),
    (_case(solve="[solve.options]\nverbose = true"), r"\[solve.options\] verbose: unknown key"),
    # the solver's strategy is not a case setting
    (_case(solve="[solve.options]\nratio_caps = []"), r"\[solve.options\] ratio_caps: unknown key"),
    (
        _case(solve="[solve.options]\nstrategy = {quasi_newton = false}"),
        r"\[solve.options\] strategy: unknown key",
    ),
    (_case(solve="[solve.options]\nmax_iter = 0"), r"\[solve.options\] max_iter: max_iter must"),
    (
        _case(solve='[solve.options]\nlinear_solver = "magic"'),
        r"\[solve.options\] linear_solver: linear_solver must be one of",
    ),
    (_case(solve="[solve.guards]\nsurcharge = -1"), r"\[solve.guards\] surcharge: surcharge must"),
    (
        _case(output='files = ["pdf"]'),
        r'\[output\] files: must be a list of "json", "vtu" or "png", got \["pdf"\]',
    ),
    (_case(output="erf_fit = 1"), r"\[output\] erf_fit: must be true or false"),
    (_case(output="points = [1.0, 2.0]"), r"\[output\] points: must be a list of \[r, z\]"),
    (_case(output='name = "a/b"'), r"\[output\] name: must be a file stem"),
    (_case(output="directory = 5"), r"\[output\] directory: must be a path"),
    (_case(output="where = 1"), r"\[output\] where: unknown key"),
    (
        _case(mesh='file = "m.msh"\nkind = "spherical"'),
        r'^\[mesh\] kind: must be "axisymmetric" or "planar", got "spherical"$',
    ),
    # a mesh file says neither how to read it nor how fast its walls turn: both required
    (
        _case(mesh='file = "m.msh"\nrate = 0.16'),
        r'^\[mesh\] kind: a mesh file needs kind = "axisymmetric" or "planar"$',
    ),
    (
        _case(mesh='file = "m.msh"\nkind = "axisymmetric"'),
        r"^\[mesh\] rate: a mesh file needs rate = <Omega in rad/s>, > 0$",
    ),
    (
        _case(mesh='file = "m.msh"\nkind = "planar"'),
        r"^\[mesh\] rate: a mesh file needs rate = <V in m/s>, > 0$",
    ),
    (
        _case(mesh='file = "m.msh"\nkind = "planar"\nrate = -1'),
        r"^\[mesh\] rate: must be > 0 \(V in m/s\), got -1.0$",
    ),
    (
        _case(mesh=MSH + 'sha256 = "00ff"', boundaries='top = "free_surface"'),
        r'\[mesh\] sha256: the file .*m.msh\' has SHA-256 [0-9a-f]{64}, not "00ff"',
    ),
    (
        _case(output="points = [[0.02, 0.01], [0.05, 0.01]]"),
        r"\[output\] points: a point is outside the mesh: \(0.05, 0.01\) m \(1 such points\)",
    ),
    (_case(solve="element = 2"), r"\[solve\] element: must be an element name"),
]


@pytest.mark.parametrize("text, match", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_case_files(tmp_path, text, match):
    (tmp_path / "m.msh").write_text("not a mesh")
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=match):
        load_case(path)


def test_bad_case_file_through_main(tmp_path, capsys):
    path = _write(tmp_path, _case(material="d = 0.002\nmu_s = 12.0"))
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[material] mu_s: mu_s must be in (0, 10)" in err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read the case file" in capsys.readouterr().err


def test_unreadable_mesh_file(tmp_path):
    (tmp_path / "m.msh").write_text("not a mesh")
    path = _write(tmp_path, _case(mesh=MSH, boundaries='top = "free_surface"'))
    with pytest.raises(InputError) as info:
        load_case(path)
    assert str(info.value) == (
        f"[mesh] file: {str(tmp_path / 'm.msh')!r} is not a readable Gmsh mesh: meshio's Gmsh "
        "reader stops at its first line, 'not a mesh' (a Gmsh file begins with $MeshFormat)"
    )
    path = _write(tmp_path, _case(mesh=MSH))
    with pytest.raises(InputError, match=r"\[boundaries\]: a mesh file needs a condition"):
        load_case(path)


def test_a_garbage_mesh_file_is_one_line_on_the_command_line(tmp_path, capsys):
    """Through ``run``: one line on stderr naming the file, that it is not a readable Gmsh
    mesh and meshio's reason; nothing of meshio's own printing."""
    (tmp_path / "m.msh").write_bytes(b"\x00\x01garbage\n" * 20)
    path = _write(tmp_path, _case(mesh=MSH, boundaries='top = "free_surface"'))
    assert main(["run", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("granular-fluidity: error: [mesh] file: '")
    assert "m.msh' is not a readable Gmsh mesh: meshio" in err
    assert "SI units" not in err


def test_mesh_file_tags_and_conditions_in_toml_terms(tmp_path):
    """The conditions against the tags of a mesh file, phrased as the case file writes them."""
    write_disk_msh(tmp_path / "m.msh")
    full = 'disk = {rough = 1.0}\nfloor = {rough = 0.0}\nouter = {rough = 0.0}\naxis = "smooth"\n'
    cases = [
        (full, r"^\[boundaries\]: the mesh's tag 'top' has no condition: add top = \"smooth\", "),
        (
            full + 'top = "free_surface"\nlid = "smooth"\n',
            r"^\[boundaries\] lid: the mesh has no tag 'lid'; its tags are ",
        ),
        (
            full.replace("{rough = 1.0}", '"smooth"').replace("{rough = 0.0}", '"smooth"')
            + 'top = "free_surface"\n',
            r"^\[boundaries\]: no boundary is \{rough = <rate>\} or \{plate = <rate>\}",
        ),
    ]
    for boundaries, match in cases:
        path = _write(tmp_path, _case(mesh=MSH, boundaries=boundaries))
        with pytest.raises(InputError, match=match) as info:
            load_case(path)
        assert "conditions[" not in str(info.value) and "('rough'" not in str(info.value)


def test_case_from_dict_is_load_case(tmp_path, monkeypatch):
    """The tables of a case file as a dict (relative paths relative to base_dir) give the
    same case as the file; normalize_case's form of them too (the same solve); a case that
    writes nothing refuses the [output] file keys and writes nothing."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python < 3.11
        import tomli as tomllib

    from granular_fluidity import solve_mesh_cell

    path = _write(tmp_path, CHANNEL)
    tables = tomllib.loads(path.read_text())
    a = load_case(path)
    b = case_from_dict(tables, tmp_path, name="case", path=path)
    assert a.path == b.path == path and a.out_dir == b.out_dir == tmp_path / "results"
    for c in (a, b):
        assert (c.d, c.material.A, c.refine, c.element, c.options.max_iter) == (
            0.0022,
            0.5,
            1,
            "P1",
            60,
        )
        assert c.points == ((0.02, 0.02), (0.03, 0.01)) and c.erf_fit is True
    np.testing.assert_array_equal(a.cell.mesh.p, b.cell.mesh.p)
    assert a.cell.conditions == b.cell.conditions
    del tables["output"]["directory"]
    norm = normalize_case(tables, tmp_path, writes=False)
    assert norm["material"] == {
        **{k: getattr(GLASS_BEADS, k) for k in ("mu_s", "b", "rho_s", "phi", "t0")},
        "A": 0.5,
        "d": 0.0022,
    }
    assert norm["solve"] == {
        "form": "pnas2013",
        "refine": 1,
        "G": 9.81,
        "element": "P1",
        "options": {"max_iter": 60},
    }
    assert norm["output"] == {"erf_fit": True, "points": [[0.02, 0.02], [0.03, 0.01]]}
    assert json.loads(json.dumps(norm)) == norm  # JSON as it is
    monkeypatch.chdir(tmp_path)  # the default base_dir: "."
    c = case_from_dict(norm, writes=False)
    assert c.files == () and c.raw == norm
    sol = solve_case(c)
    ref = solve_mesh_cell(a.cell, 0.0022, material=a.material, refine=1, element="P1")
    np.testing.assert_array_equal(sol.u, ref.u)
    summary = case_summary(c, sol)
    assert summary["R_c_m"] == pytest.approx(0.02, abs=0.05e-3) and len(summary["points"]) == 2
    _, _, written = run_case(c)
    assert written == [] and c.out_dir == tmp_path / "out"
    assert not c.out_dir.exists()
    with pytest.raises(InputError, match=r"\[output\] files: not used here"):
        case_from_dict({**tables, "output": {"files": ["json"]}}, writes=False)
    with pytest.raises(InputError, match=r"\[output\] name: not used here"):
        normalize_case({**tables, "output": {"name": "x"}}, writes=False)


@pytest.mark.parametrize(
    "conditions, match",
    [
        ({"a": ("rough", 1.0), "b": "smooth"}, r'no boundary is "free_surface" or \{plate'),
        ({"a": "free_surface", "b": "smooth"}, r"no boundary is \{rough = <rate>\}.*nothing moves"),
        ({"a": "free_surface", "b": ("rough", 1.0)}, None),
        ({"a": ("plate", 1.0), "b": "smooth"}, None),
    ],
)
def test_a_mesh_cell_needs_a_pressure_reference_and_a_drive(conditions, match):
    """[boundaries] of a mesh: a free surface or a plate sets the pressure, a rough wall or a
    plate moves the material; either missing is an InputError saying which."""
    from granular_fluidity.workflows.case_tables import check_conditions

    if match is None:
        check_conditions(("a", "b"), conditions)
        return
    with pytest.raises(InputError, match=match):
        check_conditions(("a", "b"), conditions)
