"""The ``granular-fluidity`` command line: every subcommand at a coarse mesh writes its JSON
summary, PNG and .vtu (sweep: records JSON, W-H PNG and one JSON per case); user errors give
exit status 2 and exactly one line on stderr; the material flags reach every solve and every
JSON; the sweep's progress (tqdm bar on a terminal, one line per case always); a bug (any
exception but an input error) gives its traceback and exit status EXIT_BUG.

Most runs call ``main()`` in this process (fast); a few go through ``python -m
granular_fluidity.cli`` in a subprocess to check the real exit status and stderr.
"""

import functools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

import _bvp_reference as bvp
from granular_fluidity.cli.main import main
from granular_fluidity.cli.parser import build_parser

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(args, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "granular_fluidity.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
        check=False,
    )


def _one(out: Path, pattern: str) -> Path:
    files = sorted(out.glob(pattern))
    assert len(files) == 1, (pattern, files)
    assert files[0].stat().st_size > 0
    return files[0]


def _check_png(path: Path) -> None:
    assert path.read_bytes().startswith(PNG_MAGIC)


def _check_vtu(path: Path, fields=("omega", "g", "mu", "I", "P")) -> meshio.Mesh:
    m = meshio.read(path)
    for f in fields:
        assert f in m.point_data, f
    return m


def test_split_bottom_subprocess(tmp_path):
    """Through the real entry point; H/d < 5 warns in one line, and still succeeds."""
    p = _run(
        ["split-bottom", "--d", "2.2", "--H", "10", "--h-over-d", "1", "--out", str(tmp_path / "o")]
    )
    assert p.returncode == 0, p.stderr
    assert "newton" in p.stdout and "R_c =" in p.stdout  # Newton residuals, then the result
    err = p.stderr.strip().splitlines()
    assert err and all(line.startswith("granular-fluidity: warning:") for line in err), err
    out = tmp_path / "o"
    rec = json.loads(_one(out, "*.json").read_text())
    assert rec["converged"] and {"R_c_m", "W_m", "d_m", "H_m"} <= rec.keys()
    assert rec["d_m"] == pytest.approx(2.2e-3) and rec["H_m"] == pytest.approx(10e-3)
    _check_png(_one(out, "*.png"))
    _check_vtu(_one(out, "*.vtu"), ("omega", "v_theta", "g", "mu", "I", "P"))


def test_split_bottom_defaults_are_the_papers():
    a = build_parser().parse_args(["split-bottom"])
    assert (a.H, a.d, a.Ri, a.Rs, a.Ro, a.Omega, a.h_over_d, a.form, a.out) == (
        20.0,
        1.2,
        65.0,
        85.0,
        105.0,
        0.16,
        0.25,
        "pnas2013",
        "out",
    )


def test_deep(tmp_path, capsys):
    out = tmp_path / "deep"
    rc = main(
        [
            "deep",
            "--Rs",
            "40",
            "--Ro",
            "60",
            "--H",
            "20",
            "30",
            "--d",
            "2.2",
            "--h-over-d",
            "1",
            "--out",
            str(out),
        ]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "[1/2]" in cap.out and "[2/2]" in cap.out and "newton" in cap.out
    summary = json.loads(_one(out, "*.json").read_text())
    pts = summary["points"]
    assert [p["H_m"] for p in pts] == pytest.approx([20e-3, 30e-3])
    assert all(0 <= p["omega_p"] <= 1 and p["converged"] for p in pts)
    assert pts[1]["omega_p"] > pts[0]["omega_p"]  # the central dome starts to turn
    assert summary["Rs_m"] == pytest.approx(40e-3) and summary["Ri_m"] == 0.0
    _check_png(_one(out, "*.png"))
    vtus = sorted(out.glob("*.vtu"))
    assert len(vtus) == 2
    m = _check_vtu(vtus[0])
    assert m.points[:, 0].min() == 0.0  # no inner wall: the mesh reaches the axis


def test_annular_shear(tmp_path, capsys):
    """The paper's annular cell (Ri 51, Ro 63, H 10 mm; d = 1 mm here, h = 0.5 d) through the
    CLI, against the independent 1-D radial reference of tests/_bvp_reference.py (solve_bvp;
    the slow flow is r-only, see tests/test_flows.py::test_annular_shear_is_radial_and_matches_1d).

    Measured differences CLI - reference at this mesh (h = 0.5 d; at h = 0.25 d / 0.125 d in
    brackets) and the tolerances (about 1.35x the measured value):
    * v/(Omega Ri) at mid-height, largest difference over the flowing nodes (v >= 1e-3):
      0.029 (0.0074 / 0.0016, second order in h) -> 0.04;
    * decay length: -1.19% (-0.15% / -0.09%) -> 1.6%;
    * torque on the inner wall, from the reactions, against 2 pi C int P dz: -0.29%
      (-0.31% / -0.25%: the 1-D reduction's own error, the pressure enters g_loc through its
      depth average) -> 0.4%. The torque is proportional to the pressure, so a pressure off by
      2% fails here.
    """
    out = tmp_path / "ann"
    rc = main(["annular-shear", "--d", "1", "--h-over-d", "0.5", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "newton" in cap.out and "decay length" in cap.out
    s = json.loads(_one(out, "*.json").read_text())
    assert s["converged"]
    Ri, Ro, H, d, Om = 51e-3, 63e-3, 10e-3, 1e-3, 1e-4
    assert s["Ri_m"] == pytest.approx(Ri) and s["Ro_m"] == pytest.approx(Ro)
    assert s["H_m"] == pytest.approx(H) and s["d_m"] == pytest.approx(d)
    assert s["Omega_rad_s"] == pytest.approx(Om) and s["h_m"] == pytest.approx(0.5 * d)
    x = np.array(s["distance_from_inner_wall_mid_d"])
    v = np.array(s["v_over_wall_speed_mid"])
    assert x[0] == 0.0 and v[0] == pytest.approx(1.0) and v[-1] == pytest.approx(0.0, abs=1e-15)
    assert np.all(v >= -1e-12) and np.all(v <= 1.0 + 1e-12)
    assert "R_c_m" not in s  # no erf fit outside the split-bottom cell

    P_eff = bvp.annular_effective_pressure(H, d, s["surcharge"])
    ref = bvp.annular_shear(Ri, Ro, d, Om, P_eff)
    r = Ri + x * d
    v_ref = ref.sol(r)[2] * r / Ri  # v_theta / (Omega Ri)
    flowing = v >= 1e-3
    assert np.count_nonzero(flowing) >= 10  # the band spans several d
    assert np.max(np.abs(v - v_ref)[flowing]) <= 0.04
    lam_ref = bvp.decay_length(x, v_ref, s["fit_window_v_over_wall_speed"])
    assert s["decay_length_mid_d"] == pytest.approx(lam_ref, rel=0.016)
    T_ref = bvp.annular_torque(ref.p[0], H, d, s["surcharge"])
    assert s["torque_inner_wall_Nm"] == pytest.approx(T_ref, rel=0.004)
    assert s["torque_inner_wall_Nm"] == s["torque_rotating_Nm"] > 0
    _check_png(_one(out, "*.png"))
    _check_vtu(_one(out, "*.vtu"), ("omega", "v_theta", "g"))


# measured CLI - reference differences of the default linear-shear run (100 elements, 0.1 d)
# per form: (mu_plate relative, largest |v/V| difference over v/V >= 1e-3, decay length
# relative), and the tolerances, about 1.5x (see test_linear_shear)
LINEAR_SHEAR_ERRORS = {
    "pnas2013": ((-1.04e-3, 7.4e-4, -4.7e-4), (1.6e-3, 1.1e-3, 7e-4)),
    "dynamic2014": ((2.6e-4, 8.6e-5, 3.3e-4), (4e-4, 1.3e-4, 5e-4)),
}


@pytest.mark.parametrize("form", sorted(LINEAR_SHEAR_ERRORS))
def test_linear_shear(tmp_path, capsys, form):
    """The default linear-shear run (d = 1 mm, depth 10 mm, 100 elements, p_top = 6.67 phi
    rho_s G d, V = 1e-3 sqrt(G d)) against the same flow solved by the 1-D solve_bvp reference
    of tests/_bvp_reference.py.

    The differences are the package's discretization error: at 25/50/100/200/400 elements the
    largest v/V difference is 1.2e-2/2.9e-3/7.4e-4/2.0e-4/5.1e-5 (pnas2013; second order),
    and the stress ratio at the plate -1.7e-3/-1.0e-3/-3.3e-4/-8.9e-5 from 50 elements on.
    Tolerances: LINEAR_SHEAR_ERRORS (about 1.5x the value measured at 100 elements).

    mu_plate > mu_s is a theorem, not a tolerance: mu = tau/P is largest at the plate (P
    smallest there), and if mu <= mu_s everywhere then g_loc = 0 and the zero-flux fluidity
    equation integrated over the column gives int |mu - mu_s| g = 0 (pnas2013) or
    int (mu - mu_s) g = int b sqrt(rho_s d^2/P) mu g^2 >= 0 (dynamic2014), so g = 0: no flow.
    """
    out = tmp_path / "lin"
    rc = main(["linear-shear", "--quiet", "--form", form, "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "newton" not in cap.out and "decay length" in cap.out
    s = json.loads(_one(out, "*.json").read_text())
    d, depth = 1e-3, 10e-3
    gam = bvp.PHI * bvp.RHO_S * bvp.G
    assert s["converged"] and s["depth_m"] == pytest.approx(depth) and s["form"] == form
    assert s["p_top_Pa"] == pytest.approx(6.67 * gam * d, rel=1e-12)
    assert s["V_m_s"] == pytest.approx(1e-3 * math.sqrt(bvp.G * d), rel=1e-12)
    y = np.array(s["depth_below_plate_d"])
    v = np.array(s["v_over_V"])
    assert len(y) == len(v) == 101  # 100 elements: depth / min(depth/100, 0.25 d)
    # the hydrostatic pressure below the plate, P = p_top + phi rho_s G (depth below the plate)
    np.testing.assert_allclose(s["P_Pa"], s["p_top_Pa"] + gam * y * d, rtol=1e-12)
    assert s["mu_plate"] > bvp.MU_S

    ref = bvp.linear_shear(depth, d, s["p_top_Pa"], s["V_m_s"], bvp.G, form)
    v_ref = ref.sol(depth - y * d)[2]
    mu_ref = ref.p[0] / s["p_top_Pa"]
    _, (tol_mu, tol_v, tol_lam) = LINEAR_SHEAR_ERRORS[form]
    flowing = v >= 1e-3
    assert np.count_nonzero(flowing) >= 40  # the band spans several d
    assert np.max(np.abs(v - v_ref)[flowing]) <= tol_v
    assert s["mu_plate"] == pytest.approx(mu_ref, rel=tol_mu)
    assert s["tau_Pa"] == pytest.approx(ref.p[0], rel=tol_mu)
    lam_ref = bvp.decay_length(y, v_ref, s["fit_window_v_over_V"])
    assert s["decay_length_d"] == pytest.approx(lam_ref, rel=tol_lam)
    _check_png(_one(out, "*.png"))
    _check_vtu(_one(out, "*.vtu"))


def test_linear_shear_flags_in_units(tmp_path, capsys):
    out = tmp_path / "lin2"
    rc = main(
        [
            "linear-shear",
            "--quiet",
            "--V",
            "0.1",
            "--p-top",
            "100",
            "--depth",
            "12",
            "--out",
            str(out),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    s = json.loads(_one(out, "*.json").read_text())
    assert s["V_m_s"] == pytest.approx(1e-4) and s["p_top_Pa"] == pytest.approx(100.0)
    assert s["depth_m"] == pytest.approx(12e-3)


def test_sweep(tmp_path, capsys):
    out = tmp_path / "sw"
    args = [
        "sweep",
        "--d",
        "2.2",
        "--H",
        "12",
        "16",
        "--h-over-d",
        "1",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "1/2" in cap.out and "2/2" in cap.out  # the progress counter
    s = json.loads(_one(out, "sweep_*.json").read_text())
    recs = s["records"]
    assert [r["H_m"] for r in recs] == pytest.approx([12e-3, 16e-3])
    assert all(r["converged"] and r["W_m"] > 0 for r in recs)
    assert recs[1]["W_m"] > recs[0]["W_m"]
    _check_png(_one(out, "sweep_*_W_vs_H.png"))
    assert len(list((out / "cases").glob("*.json"))) == 2
    # a rerun resumes from the per-case files
    assert main(args) == 0
    assert "2/2" in capsys.readouterr().out


def test_split_bottom_without_inner_wall(tmp_path, capsys):
    """``split-bottom --Ri 0``: a deep cell with no inner wall (Rs 40, Ro 60, H 20 mm, d 2.2 mm,
    h = d). The mesh reaches the axis, where no condition is imposed; omega stays in [0, 1]
    (maximum principle of the momentum equation with Dirichlet data 0 and 1); the torques on
    the rotating and the fixed parts balance to the Newton residual (steady flow); and it is the
    same problem as the ``deep`` subcommand's point at this H (omega_p and the torque equal to
    the Newton tolerance)."""
    flags = ["--Rs", "40", "--Ro", "60", "--H", "20", "--d", "2.2", "--h-over-d", "1", "--quiet"]
    out = tmp_path / "sb0"
    rc = main(["split-bottom", "--Ri", "0", *flags, "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "omega_p =" in cap.out
    s = json.loads(_one(out, "*.json").read_text())
    assert s["converged"] and s["Ri_m"] == 0.0 and s["Rs_m"] == pytest.approx(40e-3)
    assert 0.0 <= s["omega_p"] <= 1.0
    assert s["torque_rotating_Nm"] > 0
    assert s["torque_fixed_Nm"] == pytest.approx(-s["torque_rotating_Nm"], rel=1e-6)
    assert 0.0 < s["R_c_m"] < 60e-3 and s["W_m"] > 0
    m = _check_vtu(_one(out, "*.vtu"))
    assert m.points[:, 0].min() == 0.0 and m.points[:, 0].max() == pytest.approx(60e-3)
    om = m.point_data["omega"]
    assert om.min() >= -1e-12 and om.max() <= 1.0 + 1e-12
    _check_png(_one(out, "*.png"))

    deep = tmp_path / "deep"
    assert main(["deep", *flags, "--out", str(deep)]) == 0, capsys.readouterr().err
    (pt,) = json.loads(_one(deep, "*.json").read_text())["points"]
    assert pt["omega_p"] == pytest.approx(s["omega_p"], abs=1e-7)
    assert pt["torque_rotating_Nm"] == pytest.approx(s["torque_rotating_Nm"], rel=1e-6)


# ------------------------------------------------------------- exit status 1 (no convergence)
COARSE = ["--d", "2.2", "--h-over-d", "1"]


@pytest.mark.parametrize(
    "argv",
    [["split-bottom", "--H", "11"], ["deep", "--Rs", "40", "--Ro", "60", "--H", "20"]],
    ids=["split-bottom", "deep"],
)
def test_non_converged_solve_exits_1(argv, tmp_path, capsys):
    """One Newton step cannot meet the tolerance from the Picard start (the first correction
    of ln g is O(1)): ``--max-iter 1`` fails, exit status 1, one line on stderr that says
    what to try; each writes the failed solve's record (success false, its iteration
    history) beside where the result would have gone (tests/test_cli_records.py: every
    subcommand)."""
    out = tmp_path / "o"
    rc = main([*argv, *COARSE, "--max-iter", "1", "--quiet", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 1
    err = cap.err.splitlines()
    assert len(err) == 1 and err[0].startswith("granular-fluidity: the solve did not converge")
    assert "1 iterations" in err[0] and "Traceback" not in cap.err
    assert "What to try: a larger --max-iter (it was 1)" in err[0]
    (path,) = out.glob("*_failed.json")
    rec = json.loads(path.read_text())
    assert rec["success"] is False and rec["converged"] is False
    assert "no convergence in 1 iterations" in rec["message"]
    assert rec["iterations"] == len(rec["history"]) > 0
    H = float(argv[argv.index("--H") + 1]) * 1e-3
    assert rec["case_SI"]["H"] == pytest.approx(H) and rec["material"]["d"] == 2.2e-3
    assert f"wrote {path} (the record of the failed solve)" in cap.out


def test_non_converged_subprocess_exits_1(tmp_path):
    p = _run(
        [
            "split-bottom",
            "--H",
            "11",
            *COARSE,
            "--max-iter",
            "1",
            "--quiet",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert p.returncode == 1
    assert len(p.stderr.splitlines()) == 1 and "did not converge" in p.stderr, p.stderr
    assert len(list((tmp_path / "o").glob("*.json"))) == 1  # the failed solve's record


def test_sweep_with_a_failed_case_exits_1(tmp_path, capsys, monkeypatch):
    """A sweep whose cases do not all converge still writes every record, the summary and the
    plot, names the failed case in its progress line (with its d and H), and exits 1. The
    H = 13 mm case gets one Newton step (a genuine non-converged solve), the H = 11 mm case
    the defaults."""
    import granular_fluidity.workflows.records as records
    from granular_fluidity import SolverOptions

    real = records.solve_split_bottom

    @functools.wraps(real)  # the sweep checks cases against the signature
    def one_step_at_13mm(**kw):
        if abs(kw["H"] - 13e-3) < 1e-12:
            kw["options"] = SolverOptions(max_iter=1, coarse_levels=0)
        return real(**kw)

    monkeypatch.setattr(records, "solve_split_bottom", one_step_at_13mm)
    out = tmp_path / "sw"
    rc = main(["sweep", "--H", "11", "13", *COARSE, "--workers", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 1, cap.err
    lines = [ln for ln in cap.out.splitlines() if "/2 d = " in ln]
    assert len(lines) == 2
    (bad,) = [ln for ln in lines if "FAILED" in ln]
    assert "d = 2.2 mm, H = 13 mm: FAILED: newton: no convergence in 1 iterations" in bad
    assert "(not converged)" in bad and "nan" not in bad
    (good,) = [ln for ln in lines if "FAILED" not in ln]
    assert "d = 2.2 mm, H = 11 mm: R_c = " in good
    assert "1/2 converged" in cap.out
    recs = json.loads(_one(out, "sweep_*h1d_*.json").read_text())["records"]
    assert [r["converged"] for r in recs] == [True, False]
    assert recs[1]["R_c_m"] is None and recs[1]["error"] == "SolverError"
    assert len(list((out / "cases").glob("*.json"))) == 2
    _check_png(_one(out, "sweep_*_W_vs_H.png"))


# ------------------------------------------------------------- exit status 130 (Ctrl-C)
def _interrupt_on_call(monkeypatch, module, name, n):
    """Replace ``module.name`` by a wrapper that runs the real function and raises
    KeyboardInterrupt on its n-th call (1-based); returns the list of calls."""
    real = getattr(module, name)
    calls = []

    @functools.wraps(real)  # the sweep checks cases against the signature
    def wrapper(*a, **kw):
        calls.append(kw.get("H", a[0] if a else None))
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(module, name, wrapper)
    return calls


def _interrupted(cap) -> None:
    err = cap.err.splitlines()
    assert err == ["granular-fluidity: interrupted"], cap.err


def test_interrupt_split_bottom_exits_130(tmp_path, capsys, monkeypatch):
    import granular_fluidity

    calls = _interrupt_on_call(monkeypatch, granular_fluidity, "solve_split_bottom", 1)
    out = tmp_path / "o"
    assert main(["split-bottom", "--H", "11", *COARSE, "--quiet", "--out", str(out)]) == 130
    _interrupted(capsys.readouterr())
    assert calls == [pytest.approx(11e-3)] and not out.exists()


def test_interrupt_deep_keeps_the_finished_heights(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the second height: exit 130; the first height's .vtu is complete, no
    summary JSON/PNG (they need every height)."""
    import granular_fluidity.flows.height_sweeps as flows

    _interrupt_on_call(monkeypatch, flows, "solve_split_bottom", 2)
    out = tmp_path / "o"
    rc = main(
        [
            "deep",
            "--Rs",
            "40",
            "--Ro",
            "60",
            "--H",
            "20",
            "30",
            *COARSE,
            "--quiet",
            "--out",
            str(out),
        ]
    )
    cap = capsys.readouterr()
    assert rc == 130
    _interrupted(cap)
    assert "[1/2]" in cap.out and "[2/2]" in cap.out
    vtu = _one(out, "*.vtu")
    assert vtu.name.endswith("_H20.vtu")
    _check_vtu(vtu)
    assert not list(out.glob("*.json")) and not list(out.glob("*.png"))


def test_interrupt_sweep_keeps_finished_cases_and_resumes(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the second of three cases (in this process, --workers 1): exit 130, the
    first case's file is complete and converged, no temporary files, no summary; a rerun
    takes the first case from its file (not rewritten) and solves the other two."""
    import granular_fluidity.workflows.records as records

    calls = _interrupt_on_call(monkeypatch, records, "solve_split_bottom", 2)
    out = tmp_path / "sw"
    args = ["sweep", "--H", "11", "13", "15", *COARSE, "--workers", "1", "--out", str(out)]
    assert main(args) == 130
    cap = capsys.readouterr()
    _interrupted(cap)
    assert len(calls) == 2 and "1/3" in cap.out and "2/3" not in cap.out
    files = list((out / "cases").iterdir())
    assert len(files) == 1 and files[0].suffix == ".json"  # no .tmp left
    rec = json.loads(files[0].read_text())
    assert rec["converged"] is True and rec["H_m"] == pytest.approx(11e-3)
    assert rec["case_id"] == files[0].stem
    assert not list(out.glob("sweep_*"))
    mtime = files[0].stat().st_mtime_ns

    monkeypatch.undo()
    assert main(args) == 0
    assert "3/3" in capsys.readouterr().out
    assert files[0].stat().st_mtime_ns == mtime
    assert len(list((out / "cases").glob("*.json"))) == 3


BAD = [
    (["split-bottom", "--d", "-1"], "--d"),
    (["split-bottom", "--H", "abc"], "--H"),
    (["split-bottom", "--Rs", "120"], "Rs"),  # Rs > Ro: the package's ValueError
    (["split-bottom", "--form", "nope"], "--form"),
    (["split-bottom", "--Omega", "0"], "--Omega"),
    (["split-bottom", "--h-over-d", "nan"], "--h-over-d"),
    (["deep", "--H", "40", "-5"], "--H"),
    (["deep", "--Rs", "110"], "Rs"),
    (["annular-shear", "--Ro", "40"], "Ro"),
    (["annular-shear", "--G", "-1"], "--G"),
    (["linear-shear", "--G", "0"], "p_top"),  # the package: p_top needed when G = 0
    (["linear-shear", "--V", "fast"], "--V"),
    (["sweep", "--d", "3", "--H", "5"], "H >= 5 d"),
    (["sweep", "--workers", "0"], "--workers"),
    (["no-such-command"], "invalid choice"),
]


@pytest.mark.parametrize("argv,needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_user_errors_in_process(argv, needle, tmp_path, capsys):
    try:
        rc = main([*argv, "--out", str(tmp_path / "x")] if argv[0] != "no-such-command" else argv)
    except SystemExit as e:  # argparse exits
        rc = e.code
    cap = capsys.readouterr()
    assert rc == 2
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("granular-fluidity") and "error" in lines[0]
    assert needle in lines[0]
    assert "Traceback" not in cap.err


@pytest.mark.parametrize(
    "argv",
    [
        ["split-bottom", "--d", "-1"],
        ["split-bottom", "--H", "abc"],
        ["split-bottom", "--Rs", "120", "--Ro", "105"],
    ],
)
def test_user_errors_subprocess(argv, tmp_path):
    p = _run([*argv, "--out", str(tmp_path / "x")])
    assert p.returncode == 2
    assert len(p.stderr.splitlines()) == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "x").exists()  # nothing written for a refused run


def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("")
    assert main(["linear-shear", "--out", str(f)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "not a directory" in err[0]


def test_help_gives_units():
    ap = build_parser()
    sub = next(a for a in ap._actions if a.dest == "command")
    for name, parser in sub.choices.items():
        text = parser.format_help()
        for action in parser._actions:
            if action.dest in ("H", "d", "Ri", "Rs", "Ro", "depth"):
                assert "mm" in (action.help or ""), (name, action.dest)
            if action.dest == "Omega":
                assert "rad/s" in action.help, name
        assert "--out" in text


def test_linear_solver_flag(tmp_path, capsys):
    assert build_parser().parse_args(["split-bottom"]).linear_solver == "auto"
    assert build_parser().parse_args(["sweep", "--H", "10"]).linear_solver == "auto"
    res = {}
    for ls in ("direct", "amg"):
        out = tmp_path / ls
        rc = main(["linear-shear", "--quiet", "--linear-solver", ls, "--out", str(out)])
        assert rc == 0, capsys.readouterr().err
        res[ls] = json.loads(_one(out, "*.json").read_text())
    assert res["amg"]["decay_length_d"] == pytest.approx(res["direct"]["decay_length_d"], rel=1e-6)
    with pytest.raises(SystemExit) as exc:
        main(["linear-shear", "--linear-solver", "lu"])
    assert exc.value.code == 2 and "--linear-solver" in capsys.readouterr().err


# ------------------------------------------------------------- the material flags
import dataclasses

from granular_fluidity import GLASS_BEADS, Material
from granular_fluidity.cli import common as cli_common
from granular_fluidity.cli import flow_commands as cli_flows
from granular_fluidity.cli import main as cli_main_module
from granular_fluidity.cli import parser as cli_parser
from granular_fluidity.cli import sweep_command as cli_sweep
from granular_fluidity.model.materials import field_range_text

SUBCOMMANDS = ("split-bottom", "deep", "annular-shear", "linear-shear", "sweep")
#: every Material field but d and t0 has its own flag; d is the --d flag (mm) every subcommand
#: has, and t0 (flows in time only) has none
MATERIAL_FLAGS = {
    f.name: "--" + f.name.replace("_", "-")
    for f in dataclasses.fields(Material)
    if f.name not in ("d", "t0")
}


def _subparsers():
    ap = build_parser()
    return next(a for a in ap._actions if a.dest == "command").choices


def test_every_material_field_is_a_flag_with_its_default_in_help():
    """The five fields of the steady model (mu_s, b, A, rho_s, phi) on every subcommand, the
    default taken from GLASS_BEADS and printed in --help with the allowed range; d is --d,
    and t0 (flows in time only) has no flag."""
    assert set(MATERIAL_FLAGS) == {"mu_s", "b", "A", "rho_s", "phi"}
    subs = _subparsers()
    assert all("--t0" not in p.format_help() for p in subs.values())
    # run takes its material from the case file's [material] section (tests/test_case_file.py)
    # calibrate has the flags too: they give the start and fixed values (test_calibration.py)
    assert set(subs) == set(SUBCOMMANDS) | {"run", "calibrate", "incline", "transient"}
    for name, parser in ((n, p) for n, p in subs.items() if n != "run"):
        text = " ".join(parser.format_help().split())
        actions = {a.dest: a for a in parser._actions}
        if name != "calibrate":  # calibrate reads d per cell from its CSV
            assert "d" in actions and "--d" in actions["d"].option_strings, name
        for field, flag in MATERIAL_FLAGS.items():
            a = actions[field]
            default = getattr(GLASS_BEADS, field)
            assert a.option_strings == [flag] and a.default == default, (name, field)
            assert f"default {default:g}" in a.help and field_range_text(field) in a.help
            assert flag in text and f"(default {default:g})" in text, (name, flag)


def test_material_flags_make_the_material():
    argv = ["--mu-s", "0.5", "--b", "1.1", "--A", "0.6", "--rho-s", "2500", "--phi", "0.58"]
    for name in SUBCOMMANDS:
        args = build_parser().parse_args([name, *argv])
        assert cli_common.material_of(args) == Material(
            mu_s=0.5, b=1.1, A=0.6, rho_s=2500.0, phi=0.58
        ), name
        assert cli_common.material_of(build_parser().parse_args([name])) == GLASS_BEADS


BAD_MATERIAL = [
    ("--mu-s", "0"),
    ("--mu-s", "10"),
    ("--mu-s", "-0.3"),
    ("--b", "0"),
    ("--b", "inf"),
    ("--A", "-0.48"),
    ("--A", "nan"),
    ("--rho-s", "0"),
    ("--rho-s", "heavy"),
    ("--phi", "0"),
    ("--phi", "1.01"),
]


@pytest.mark.parametrize("sub", SUBCOMMANDS)
@pytest.mark.parametrize("flag,value", BAD_MATERIAL, ids=[f"{f}={v}" for f, v in BAD_MATERIAL])
def test_bad_material_flag_exits_2(sub, flag, value, tmp_path, capsys):
    """A value the Material dataclass refuses: exit 2 before any solve, one line naming the
    flag and (for a number) the allowed range, nothing written."""
    with pytest.raises(SystemExit) as exc:
        main([sub, flag, value, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"granular-fluidity {sub}: error: argument {flag}:")
    field = flag[2:].replace("-", "_")
    if value != "heavy":
        assert field_range_text(field) in err[0] or "finite" in err[0], err[0]
    else:
        assert "expected a number" in err[0]
    assert not (tmp_path / "x").exists()


def test_material_flag_edges_as_the_dataclass():
    """The flag accepts what Material accepts at the edges of its ranges (phi = 1 closed,
    mu_s near 10 open) and nothing it refuses."""
    ok = build_parser().parse_args(["split-bottom", "--phi", "1", "--mu-s", "9.99"])
    assert Material(**{f: getattr(ok, f) for f in MATERIAL_FLAGS}).phi == 1.0
    with pytest.raises(ValueError):
        dataclasses.replace(GLASS_BEADS, mu_s=10.0)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["split-bottom", "--mu-s", "10"])


# coarse runs of each subcommand, and how to read a stress and a kinematic result from them
COARSE_RUNS = {
    "split-bottom": ["--d", "2.2", "--H", "12", "--h-over-d", "1", "--quiet"],
    "deep": ["--Rs", "40", "--Ro", "60", "--H", "20", "--d", "2.2", "--h-over-d", "1", "--quiet"],
    "annular-shear": ["--d", "1", "--h-over-d", "1", "--quiet"],
    "linear-shear": ["--quiet"],
    "sweep": ["--d", "2.2", "--H", "12", "--h-over-d", "1", "--workers", "1"],
}
COARSE_D = {
    "split-bottom": 2.2e-3,
    "deep": 2.2e-3,
    "annular-shear": 1e-3,
    "linear-shear": 1e-3,
    "sweep": 2.2e-3,
}


def _stress_and_kinematics(sub: str, s: dict) -> tuple[float, float]:
    if sub == "deep":
        return s["points"][0]["torque_rotating_Nm"], s["points"][0]["omega_p"]
    if sub == "annular-shear":
        return s["torque_rotating_Nm"], s["decay_length_mid_d"]
    if sub == "linear-shear":
        return s["tau_Pa"], s["mu_plate"]
    if sub == "sweep":
        return s["records"][0]["torque_rotating_Nm"], s["records"][0]["W_m"]
    return s["torque_rotating_Nm"], s["W_m"]


def _cli_json(sub: str, extra: list, out: Path, capsys) -> dict:
    rc = main([sub, *COARSE_RUNS[sub], *extra, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    capsys.readouterr()
    return json.loads(_one(out, "*.json").read_text())


@pytest.mark.parametrize("sub", SUBCOMMANDS)
def test_rho_s_reaches_every_solve_and_json(sub, tmp_path, capsys):
    """Every subcommand writes the material it used, and passes it to its solve. The check is
    exact: the kinematics depend on the grain density only through P / rho_s (in g_loc and the
    fluidity floor), which doubling rho_s leaves unchanged, while the pressure and every stress
    double (P = phi rho_s G depth + a load proportional to phi rho_s). So --rho-s 4900 gives the
    same W / omega_p / decay length / mu at the plate and twice the torque (or tau)."""
    base = _cli_json(sub, [], tmp_path / "base", capsys)
    heavy = _cli_json(sub, ["--rho-s", "4900"], tmp_path / "heavy", capsys)
    d = COARSE_D[sub]
    want = {**dataclasses.asdict(GLASS_BEADS), "d": d}
    if sub == "sweep":  # the summary: d per case; each case: its d
        assert base["material"] == {**want, "d": None}
        assert base["records"][0]["case"]["material"] == pytest.approx(want)
        assert heavy["records"][0]["case"]["material"]["rho_s"] == 4900.0
        assert len(list((tmp_path / "heavy" / "cases").glob("*.json"))) == 1
    else:
        assert base["material"] == pytest.approx(want)
        assert heavy["material"] == pytest.approx({**want, "rho_s": 4900.0})
    (t0, k0), (t1, k1) = _stress_and_kinematics(sub, base), _stress_and_kinematics(sub, heavy)
    assert t0 > 0 and t1 == pytest.approx(2.0 * t0, rel=1e-9)
    assert k1 == pytest.approx(k0, rel=1e-9)


def test_sweep_rerun_with_another_material_solves_again(tmp_path, capsys):
    """The material is part of each case's id: a rerun in the same --out with --A 0.6 does
    not resume from the A = 0.48 files (it would report the old W), it solves anew."""
    out = tmp_path / "sw"
    base = _cli_json("sweep", [], out, capsys)
    wide = _cli_json("sweep", ["--A", "0.6"], tmp_path / "other", capsys)
    assert main(["sweep", *COARSE_RUNS["sweep"], "--A", "0.6", "--out", str(out)]) == 0
    capsys.readouterr()
    again = json.loads(_one(out, "sweep_*_A0.6.json").read_text())
    assert len(list(out.glob("sweep_*.json"))) == 2  # the A = 0.48 summary is kept
    assert len(list((out / "cases").glob("*.json"))) == 2
    assert again["material"]["A"] == 0.6
    assert again["records"][0]["W_m"] == pytest.approx(wide["records"][0]["W_m"], rel=1e-12)
    assert again["records"][0]["W_m"] > 1.05 * base["records"][0]["W_m"]


def test_A_widens_the_shear_band(tmp_path, capsys):
    """--A 0.6: the JSON says A = 0.6 and the band is wider than with the default 0.48
    (the cooperativity length is proportional to A). Measured at this coarse mesh (d = 2.2 mm,
    H = 12 mm, h = d): W = 6.193 mm (A = 0.48) and 6.647 mm (A = 0.6), +7.3%."""
    base = _cli_json("split-bottom", [], tmp_path / "base", capsys)
    wide = _cli_json("split-bottom", ["--A", "0.6"], tmp_path / "wide", capsys)
    assert base["material"]["A"] == 0.48 and wide["material"]["A"] == 0.6
    assert wide["W_m"] > 1.05 * base["W_m"]


def test_mu_s_sets_the_yield_stress_ratio(tmp_path, capsys):
    """Linear shear: mu at the plate exceeds mu_s (a theorem, see test_linear_shear). With the
    default mu_s it is about 0.398, so --mu-s 0.45 must raise it above 0.45."""
    base = _cli_json("linear-shear", [], tmp_path / "base", capsys)
    high = _cli_json("linear-shear", ["--mu-s", "0.45"], tmp_path / "high", capsys)
    assert high["material"]["mu_s"] == 0.45
    assert base["mu_plate"] < 0.45 < high["mu_plate"]


def test_b_enters_as_the_rate_sensitivity(tmp_path, capsys):
    """b scales the local fluidity as 1/b, so (b, V) and (2 b, V/2) give the fluidity times
    1/2 and the same stress ratio mu = gamma_dot / g. Only the fluidity floor (1e-9 of the
    inertial rate) does not scale: without it (the API's fluidity_floor=0) mu at the plate
    agrees to 2e-16; with it, as here, it differs by 1.0e-7 (measured; tolerance 1e-6), while
    doubling b at the same V raises it by 1.2e-2 (0.3984 -> 0.4031): a larger b needs a
    larger stress ratio to shear at the same rate."""
    base = _cli_json("linear-shear", [], tmp_path / "base", capsys)
    V_mm_s = base["V_m_s"] * 1e3
    same = _cli_json(
        "linear-shear",
        ["--b", repr(2 * GLASS_BEADS.b), "--V", repr(V_mm_s / 2)],
        tmp_path / "same",
        capsys,
    )
    steep = _cli_json("linear-shear", ["--b", repr(2 * GLASS_BEADS.b)], tmp_path / "steep", capsys)
    assert same["material"]["b"] == steep["material"]["b"] == 2 * GLASS_BEADS.b
    assert same["mu_plate"] == pytest.approx(base["mu_plate"], rel=1e-6)
    assert steep["mu_plate"] > base["mu_plate"] + 0.003


def test_phi_sets_the_pressure(tmp_path, capsys):
    """--phi 0.31: the plate's default load 6.67 phi rho_s G d and the hydrostatic pressure
    of the solve, P = p_top + phi rho_s G (depth below the plate), both with phi = 0.31."""
    s = _cli_json("linear-shear", ["--phi", "0.31"], tmp_path / "phi", capsys)
    assert s["material"]["phi"] == 0.31
    gam = 0.31 * GLASS_BEADS.rho_s * 9.81
    d = 1e-3
    assert s["p_top_Pa"] == pytest.approx(6.67 * gam * d, rel=1e-12)
    y = np.array(s["depth_below_plate_d"])
    np.testing.assert_allclose(s["P_Pa"], s["p_top_Pa"] + gam * y * d, rtol=1e-12)


# ------------------------------------------------------------- the sweep's progress
def test_sweep_progress_without_a_terminal(tmp_path, capsys):
    """Not on a terminal (as in CI): no bar, one line per case on stdout."""
    main(
        [
            "sweep",
            *COARSE_RUNS["sweep"][:2],
            "--H",
            "11",
            "13",
            "--h-over-d",
            "1",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    cap = capsys.readouterr()
    lines = [ln for ln in cap.out.splitlines() if "/2 d = 2.2 mm" in ln]
    assert [ln.split()[0] for ln in lines] == ["1/2", "2/2"]
    assert "\r" not in cap.err and "case/s" not in cap.err and "s/case" not in cap.err


class _FakeTerminal:
    """A text stream that says it is a terminal (to see the bar tqdm would draw)."""

    def __init__(self):
        self.parts = []

    def write(self, text):
        self.parts.append(text)
        return len(text)

    def flush(self):
        pass

    def isatty(self):
        return True

    @property
    def text(self):
        return "".join(self.parts)


def test_sweep_progress_bar_on_a_terminal(tmp_path, capsys, monkeypatch):
    """On a terminal: tqdm's bar on stderr, with the count, a rate and the time left; the
    per-case lines still go to stdout, one per case."""
    term = _FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    rc = main(
        [
            "sweep",
            "--d",
            "2.2",
            "--H",
            "11",
            "13",
            "--h-over-d",
            "1",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    out = capsys.readouterr().out
    monkeypatch.undo()
    assert rc == 0, term.text
    bar = term.text
    assert "sweep" in bar and "2/2" in bar and "\r" in bar
    assert "case/s" in bar or "s/case" in bar  # the rate
    assert "<" in bar  # elapsed<remaining
    lines = [ln for ln in out.splitlines() if "/2 d = 2.2 mm" in ln]
    assert [ln.split()[0] for ln in lines] == ["1/2", "2/2"]


# ------------------------------------------------------------- sweep --cases FILE
# a coarse split-bottom case (tests/test_sweep_mesh.py's SPLIT) and a coarse mesh case with an
# erf fit (R_c_m and W_m but no H_m: the summary must skip it), each solved in < 0.3 s
CASES_SPLIT = {"H": 0.011, "d": 2.2e-3, "h": 1.1e-3, "options": {"coarse_levels": 0}}
CASES_CHANNEL = {
    "mesh": {"shape": "channel", "H": 0.02, "width": 0.04, "V": 0.001, "h": 0.004},
    "material": {"d": 0.002},
    "solve": {"element": "P1", "options": {"coarse_levels": 0}},
}
CASES_TOML = """
[[case]]
H = 0.011
d = 0.0022
h = 0.0011
options = {coarse_levels = 0}

[[case]]
[case.mesh]
shape = "channel"
H = 0.02
width = 0.04
V = 0.001
h = 0.004
[case.material]
d = 0.002
[case.solve]
element = "P1"
options = {coarse_levels = 0}
"""


def _no_times(obj):
    if isinstance(obj, dict):
        return {
            k: _no_times(v) for k, v in obj.items() if not k.startswith(("wall_time", "peak_rss"))
        }
    if isinstance(obj, list):
        return [_no_times(v) for v in obj]
    return obj


def test_sweep_cases_file(tmp_path, capsys):
    """--cases: a TOML file of a split-bottom and a mesh case goes to analysis.sweep as is (the
    same ids and per-case records as sweep() of the same dicts); the table and the W-H plot
    have only the split-bottom case (the channel's record has R_c and W but no H); the JSON
    gives the file, not a material. The same cases as a JSON list are the same cases: a rerun
    into the same directory resumes from the records."""
    pytest.importorskip("gmsh")
    from granular_fluidity.workflows.cases import case_id
    from granular_fluidity.workflows.sweep import sweep

    toml = tmp_path / "cases.toml"
    toml.write_text(CASES_TOML)
    out = tmp_path / "out"
    rc = main(["sweep", "--cases", str(toml), "--workers", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "2 cases from" in cap.out and "(1 split-bottom, 1 mesh)" in cap.out
    assert "1/2 d = 2.2 mm, H = 11 mm: R_c = " in cap.out
    assert "2/2 mesh case channel, d = 2 mm: R_c = " in cap.out
    assert "2/2 converged" in cap.out
    rows = [ln for ln in cap.out.splitlines() if ln.split()[:2] == ["2.2", "11"]]
    assert len(rows) == 1  # the table: the split-bottom case only
    s = json.loads(_one(out, "sweep_cases.json").read_text())
    assert s["cases_file"] == str(toml.resolve()) and "material" not in s
    ids = [case_id(CASES_SPLIT), case_id(CASES_CHANNEL)]
    assert [r["case_id"] for r in s["records"]] == ids
    split, channel = s["records"]
    assert split["H_m"] == pytest.approx(0.011) and split["band_reaches_inner_wall"] is False
    assert "H_m" not in channel and channel["W_m"] > 0 and "band_reaches_inner_wall" not in channel
    assert s["power_law_W_over_d_vs_H_over_d"]["all"]["n"] == 1
    _check_png(_one(out, "sweep_cases_W_vs_H.png"))
    direct = sweep([CASES_SPLIT, CASES_CHANNEL], tmp_path / "direct", workers=1)
    for cid, rec in zip(ids, direct):
        on_disk = json.loads((out / "cases" / f"{cid}.json").read_text())
        assert _no_times(on_disk) == _no_times(rec)
    # the same cases as JSON: found on disk, nothing solved again
    js = tmp_path / "cases.json"
    js.write_text(json.dumps([CASES_SPLIT, CASES_CHANNEL]))
    stamps = {f: f.stat().st_mtime_ns for f in (out / "cases").glob("*.json")}
    assert main(["sweep", "--cases", str(js), "--workers", "1", "--out", str(out)]) == 0
    assert "2/2 mesh case channel" in capsys.readouterr().out
    assert {f: f.stat().st_mtime_ns for f in (out / "cases").glob("*.json")} == stamps
    assert json.loads(_one(out, "sweep_cases.json").read_text())["cases_file"] == str(js)


def test_sweep_cases_mesh_file_relative_to_the_cases_file(tmp_path, capsys, monkeypatch):
    """A relative mesh-file path in a cases file is relative to the file's directory (as in a
    case file for run), not to the current one; the cases reach analysis.sweep otherwise as
    read. A sweep of mesh cases only writes no W-H plot."""
    from granular_fluidity.workflows import sweep as analysis

    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "cell.msh").write_bytes(b"mesh bytes")  # hashed for the id, never meshed here
    case = {
        "mesh": {"file": "cell.msh", "kind": "planar", "rate": 0.001},
        "boundaries": {"floor": {"rough": 0.0}},
        "material": {"d": 0.002},
    }
    (sub / "c.json").write_text(json.dumps([case, CASES_SPLIT]))
    seen = []

    def fake_sweep(cases, out_dir, **kw):
        seen.append(cases)
        return []

    monkeypatch.setattr(analysis, "sweep", fake_sweep)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "--cases", "sub/c.json", "--out", "o"]) == 0
    moved = {**case, "mesh": {**case["mesh"], "file": str((sub / "cell.msh").resolve())}}
    assert seen == [[moved, CASES_SPLIT]]
    assert len(list((tmp_path / "o").glob("sweep_c_W_vs_H.png"))) == 1
    (sub / "m.json").write_text(json.dumps([case]))
    assert main(["sweep", "--cases", "sub/m.json", "--out", "m"]) == 0
    assert not list((tmp_path / "m").glob("*.png"))
    capsys.readouterr()


def test_sweep_cases_help_examples_are_the_same_cases(tmp_path):
    """The JSON and TOML examples of ``sweep --help`` read as the same two valid cases."""
    import textwrap

    from granular_fluidity.workflows.cases import case_id

    text = cli_parser.CASES_EPILOG
    js = text.split("FILE.json::")[1].split("or as TOML")[0]
    toml = text.split("FILE.toml::")[1]
    (tmp_path / "e.json").write_text(textwrap.dedent(js))
    (tmp_path / "e.toml").write_text(textwrap.dedent(toml))
    a = cli_sweep._read_cases(str(tmp_path / "e.json"))
    b = cli_sweep._read_cases(str(tmp_path / "e.toml"))
    assert a == b and len(a) == 2 and "mesh" in a[1] and "mesh" not in a[0]
    assert len({case_id(c) for c in a}) == 2
    sweep_help = _subparsers()["sweep"].format_help()
    assert "FILE.json::" in sweep_help and "[[case]]" in sweep_help


BAD_CASES = [
    ("c.txt", "[]", "must be FILE.json"),
    ("c.json", "[", "not valid JSON"),
    ("c.json", '{"H": 0.02}', "holds a list of case objects"),
    ("c.json", "[]", "no cases"),
    ("c.json", "[1]", "cases[0] must be an object"),
    ("c.json", '[{"H": 0.02, "dd": 1}]', "cases[0]: unknown key(s) 'dd'"),  # a TypeError
    ("c.json", '[{"H": -0.02, "d": 0.001}]', "cases[0]: H must be in (0, inf) m"),
    ("c.toml", "[[case]\n", "not valid TOML"),
    ("c.toml", "x = 1\n", "unknown top-level key(s) 'x'"),
    ("c.toml", "[case]\nH = 0.02\n", "a single [case] table"),
    ("c.toml", "", "one [[case]] table per case, got none"),
    ("c.toml", '[[case]]\n[case.mesh]\nshape = "nope"\n[case.material]\nd = 0.001\n', "shape"),
    ("c.toml", '[[case]]\nmesh = {file = "none.msh"}\nmaterial = {d = 0.001}\n', "no such file"),
]


@pytest.mark.parametrize("name,text,needle", BAD_CASES, ids=[t[2] for t in BAD_CASES])
def test_sweep_bad_cases_file_exits_2(name, text, needle, tmp_path, capsys):
    """A cases file that cannot be read, is not a list of cases, or holds a bad case: exit 2,
    one line naming the file, nothing written."""
    f = tmp_path / name
    f.write_text(text)
    rc = main(["sweep", "--cases", str(f), "--workers", "1", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("granular-fluidity: error: --cases ") and needle in err[0], err[0]
    assert not (tmp_path / "x").exists()


def test_sweep_missing_cases_file_exits_2(tmp_path, capsys):
    rc = main(["sweep", "--cases", str(tmp_path / "no.json"), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1 and "cannot read the file" in err[0]


@pytest.mark.parametrize(
    "before,after",
    [
        ([], ["--d", "2.2"]),
        (["--H", "12"], []),
        ([], ["--A", "0.6"]),
        (["--max-iter", "5"], []),
        ([], ["--Ri", "0"]),
        (["--form", "dynamic2014"], []),
    ],
)
def test_sweep_cases_excludes_the_table_flags(before, after, tmp_path, capsys):
    """--cases with a flag that builds the table (either order): argparse's error, exit 2,
    one line naming both; --workers and --out go with --cases."""
    f = tmp_path / "c.json"
    f.write_text(json.dumps([CASES_SPLIT]))
    flag = (before or after)[0]
    with pytest.raises(SystemExit) as exc:
        main(["sweep", *before, "--cases", str(f), *after, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.splitlines()
    assert exc.value.code == 2 and len(err) == 1, err
    assert err[0].startswith("granular-fluidity sweep: error: argument ")
    assert "not allowed with argument" in err[0] and flag in err[0] and "--cases" in err[0]
    assert not (tmp_path / "x").exists()
    args = build_parser().parse_args(["sweep", "--cases", str(f), "--workers", "2", "--out", "o"])
    assert args.cases == str(f) and args.workers == 2 and args.d == [0.35, 0.8, 1.2, 2.2]


# ------------------------------------------------------------- bugs versus input errors
@pytest.mark.parametrize(
    "exc",
    [
        RuntimeError("boom in the solver"),
        ValueError("an internal ValueError"),
        TypeError("an internal TypeError"),
    ],
    ids=lambda e: type(e).__name__,
)
def test_internal_error_is_a_bug_with_traceback(exc, tmp_path, capsys, monkeypatch):
    """Anything but an input error is the package's fault: the traceback, a line asking to
    report it, exit status EXIT_BUG (nonzero, not 2). A plain ValueError or TypeError from
    inside the package counts as a bug too: only InputError means a bad input."""
    import granular_fluidity

    def broken(*a, **kw):
        raise exc

    monkeypatch.setattr(granular_fluidity, "solve_split_bottom", broken)
    rc = main(["split-bottom", *COARSE, "--quiet", "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == cli_main_module.EXIT_BUG and rc not in (0, 1, 2)
    assert "Traceback (most recent call last)" in cap.err
    assert f"{type(exc).__name__}: {exc}" in cap.err
    last = cap.err.splitlines()[-1]
    assert last.startswith("granular-fluidity: internal error") and "report" in last
    assert cli_main_module.ISSUES_URL in last


def test_input_error_from_inside_exits_2(tmp_path, capsys, monkeypatch):
    """An InputError from the package's validation, wherever raised: exit 2, one line, no
    traceback (its SI lengths echoed in the mm the subcommand takes)."""
    import granular_fluidity

    def refuse(*a, **kw):
        raise granular_fluidity.InputError("H must be in (0, inf) m, got -1.0")

    monkeypatch.setattr(granular_fluidity, "solve_split_bottom", refuse)
    rc = main(["split-bottom", *COARSE, "--quiet", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and err == ["granular-fluidity: error: H must be in (0, inf) mm, got -1000"]


def test_internal_error_subprocess(tmp_path):
    """The real exit status of a bug, through a Python process that breaks the solver."""
    code = (
        "import sys, granular_fluidity as g\n"
        "def broken(*a, **kw):\n    raise RuntimeError('boom')\n"
        "g.solve_split_bottom = broken\n"
        "from granular_fluidity.cli.main import main\n"
        f"sys.exit(main(['split-bottom', '--out', {str(tmp_path / 'o')!r}]))\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert p.returncode not in (0, 2) and p.returncode == cli_main_module.EXIT_BUG
    assert "Traceback" in p.stderr and "RuntimeError: boom" in p.stderr
    assert "please report it" in p.stderr


def test_split_bottom_runs_of_different_cells_keep_their_files(tmp_path, capsys):
    """Two runs into one directory that differ in a flag that changes the answer (here the
    material's A) write files of different names; the paper's cell keeps its plain name."""
    out = tmp_path / "o"
    base = ["split-bottom", "--H", "11", *COARSE, "--quiet", "--out", str(out)]
    assert main(base) == 0
    assert main([*base, "--A", "0.96"]) == 0
    assert main([*base, "--Rs", "80", "--A", "0.96"]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in out.glob("*.json"))
    assert names == [  # the coarse mesh (--h-over-d 1) is named too: it changes the answer
        "split_bottom_d2.2_H11_pnas2013_Rs80_h1_A0.96.json",
        "split_bottom_d2.2_H11_pnas2013_h1.json",
        "split_bottom_d2.2_H11_pnas2013_h1_A0.96.json",
    ]
    a = json.loads((out / "split_bottom_d2.2_H11_pnas2013_h1_A0.96.json").read_text())
    assert a["material"]["A"] == 0.96
    # the paper's cell, with every default, keeps the plain name
    defaults = cli_parser.build_parser().parse_args(["split-bottom"])
    assert cli_common.named_flags(defaults, cli_flows.NAMED_FLAGS["split-bottom"]) == ""
