"""The ``granular-fluidity`` command line: every subcommand at a coarse mesh writes its JSON
summary, PNG and .vtu (sweep: records JSON, W-H PNG and one JSON per case); user errors give
exit status 2 and exactly one line on stderr.

Most runs call ``main()`` in this process (fast); a few go through ``python -m
granular_fluidity.cli`` in a subprocess to check the real exit status and stderr.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from granular_fluidity.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(args, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "granular_fluidity.cli", *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=300,
                          check=False)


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
    p = _run(["split-bottom", "--d", "2.2", "--H", "10", "--h-over-d", "1", "--out",
              str(tmp_path / "o")])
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
    assert (a.H, a.d, a.Ri, a.Rs, a.Ro, a.Omega, a.h_over_d, a.form, a.out) == \
        (20.0, 1.2, 65.0, 85.0, 105.0, 0.16, 0.25, "pnas2013", "out")


def test_deep(tmp_path, capsys):
    out = tmp_path / "deep"
    rc = main(["deep", "--Rs", "40", "--Ro", "60", "--H", "20", "30", "--d", "2.2",
               "--h-over-d", "1", "--out", str(out)])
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
    out = tmp_path / "ann"
    rc = main(["annular-shear", "--d", "1", "--h-over-d", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "newton" in cap.out and "decay length" in cap.out
    s = json.loads(_one(out, "*.json").read_text())
    assert s["converged"] and 0.5 < s["decay_length_mid_d"] < 5
    assert s["Ri_m"] == pytest.approx(51e-3) and s["Omega_rad_s"] == pytest.approx(1e-4)
    v = np.array(s["v_over_wall_speed_mid"])
    assert v[0] == pytest.approx(1.0) and np.all(np.diff(v) <= 1e-12)
    assert "R_c_m" not in s  # no erf fit outside the split-bottom cell
    _check_png(_one(out, "*.png"))
    _check_vtu(_one(out, "*.vtu"), ("omega", "v_theta", "g"))


def test_linear_shear(tmp_path, capsys):
    out = tmp_path / "lin"
    rc = main(["linear-shear", "--quiet", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "newton" not in cap.out and "decay length" in cap.out
    s = json.loads(_one(out, "*.json").read_text())
    assert s["converged"] and s["depth_m"] == pytest.approx(10e-3)
    assert 0.3 < s["mu_plate"] < 0.5 and 0.5 < s["decay_length_d"] < 3
    assert len(s["depth_below_plate_d"]) == len(s["v_over_V"]) == 101  # 100 elements
    _check_png(_one(out, "*.png"))
    _check_vtu(_one(out, "*.vtu"))


def test_linear_shear_flags_in_units(tmp_path, capsys):
    out = tmp_path / "lin2"
    rc = main(["linear-shear", "--quiet", "--V", "0.1", "--p-top", "100", "--depth", "12",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    s = json.loads(_one(out, "*.json").read_text())
    assert s["V_m_s"] == pytest.approx(1e-4) and s["p_top_Pa"] == pytest.approx(100.0)
    assert s["depth_m"] == pytest.approx(12e-3)


def test_sweep(tmp_path, capsys):
    out = tmp_path / "sw"
    args = ["sweep", "--d", "2.2", "--H", "12", "16", "--h-over-d", "1", "--workers", "1",
            "--out", str(out)]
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
        rc = main([*argv, "--out", str(tmp_path / "x")] if argv[0] != "no-such-command"
                  else argv)
    except SystemExit as e:  # argparse exits
        rc = e.code
    cap = capsys.readouterr()
    assert rc == 2
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("granular-fluidity") and "error" in lines[0]
    assert needle in lines[0]
    assert "Traceback" not in cap.err


@pytest.mark.parametrize("argv", [["split-bottom", "--d", "-1"], ["split-bottom", "--H", "abc"],
                                  ["split-bottom", "--Rs", "120", "--Ro", "105"]])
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
    assert res["amg"]["decay_length_d"] == pytest.approx(res["direct"]["decay_length_d"],
                                                         rel=1e-6)
    with pytest.raises(SystemExit) as exc:
        main(["linear-shear", "--linear-solver", "lu"])
    assert exc.value.code == 2 and "--linear-solver" in capsys.readouterr().err
