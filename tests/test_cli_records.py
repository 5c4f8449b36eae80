"""The JSON records of the command line: every subcommand writes them through
:func:`granular_fluidity.workflows.record_file.write_record` (strict JSON, the provenance
fields, atomically); a solve that fails leaves its record where the result would have gone
(``split-bottom``, ``deep``, ``annular-shear``, ``linear-shear``, ``run``); file names carry
every flag that changes the answer and differs from its default, so runs of different cells
into one directory keep their files; the progress lines say the iteration count once.

Coarse cells throughout (d = 2.2 mm at h = d, a few hundred nodes)."""

import dataclasses
import datetime
import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest

from granular_fluidity._version import __version__
from granular_fluidity.cli import common as cli_common
from granular_fluidity.cli.flow_commands import NAMED_FLAGS
from granular_fluidity.cli.main import main
from granular_fluidity.cli.parser import build_parser
from granular_fluidity.cli.sweep_command import TABLE_NAMED_FLAGS
from granular_fluidity.workflows import record_file

COARSE = ["--d", "2.2", "--h-over-d", "1"]

#: A coarse cell of each subcommand that solves one cell (deep: one height).
CELLS = {
    "split-bottom": ["split-bottom", "--H", "11", *COARSE],
    "deep": ["deep", "--Rs", "40", "--Ro", "60", "--H", "20", *COARSE],
    "annular-shear": ["annular-shear", *COARSE],
    "linear-shear": ["linear-shear", "--d", "2", "--h-over-d", "1"],
}


def _provenance_ok(rec: dict, last: bool = True) -> None:
    """``rec`` carries the provenance fields (``last``: as its last keys)."""
    assert rec["granular_fluidity_version"] == __version__
    assert datetime.date.fromisoformat(rec["date"])  # YYYY-MM-DD
    assert "commit" in rec and (rec["commit"] is None or isinstance(rec["commit"], str))
    if last:
        assert list(rec)[-3:] == list(record_file.PROVENANCE_KEYS)


# ------------------------------------------------------------------ the writer
def test_write_record_is_strict_json_with_provenance(tmp_path):
    """numpy values become lists and numbers, non-finite numbers null, the provenance fields
    follow the record's keys, the file is what the call returns, and nothing else is left in
    the directory (no temporary file)."""
    path = tmp_path / "r.json"
    rec = record_file.write_record(
        path, {"a": np.arange(3), "b": np.float64("nan"), "c": {"d": float("inf")}}
    )
    assert rec == json.loads(path.read_text())
    assert rec["a"] == [0, 1, 2] and rec["b"] is None and rec["c"] == {"d": None}
    assert list(rec)[:3] == ["a", "b", "c"]
    _provenance_ok(rec)
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_provenance_without_git(monkeypatch):
    """Outside a git checkout (git missing, or the package not tracked) the commit is None;
    in this checkout it is a short hash."""
    from granular_fluidity import _records

    _records._commit.cache_clear()
    monkeypatch.setattr(_records, "_git", lambda *a: None)
    try:
        assert record_file.provenance()["commit"] is None
    finally:
        _records._commit.cache_clear()
    monkeypatch.undo()
    commit = record_file.provenance()["commit"]
    if commit is not None:  # the tests run from a checkout, or from an installed copy
        assert re.fullmatch(r"[0-9a-f]{4,40}(\+dirty)?", commit), commit


def test_failed_solve_record_layout():
    from granular_fluidity.numerics.newton import SolverError

    err = SolverError("newton: no convergence in 2 iterations", [{"k": 0}, {"k": 1}])
    rec = record_file.failed_solve_record(err, case_SI={"H": 0.01})
    assert rec == {
        "success": False,
        "converged": False,
        "message": "newton: no convergence in 2 iterations",
        "iterations": 2,
        "case_SI": {"H": 0.01},
        "history": [{"k": 0}, {"k": 1}],
    }


# ------------------------------------------------------------------ failed solves
@pytest.mark.parametrize("sub", list(CELLS))
def test_failed_solve_leaves_its_record(sub, tmp_path, capsys):
    """``--max-iter 1`` cannot converge: exit status 1, one line on stderr with what to try,
    and the record of the failed solve (success false, the message, the cell in SI units,
    the material, every Newton step) beside the file the result would have gone to, its
    stem suffixed ``_failed``."""
    out = tmp_path / "o"
    rc = main([*CELLS[sub], "--max-iter", "1", "--quiet", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 1
    err = cap.err.splitlines()
    assert err[-1].startswith("granular-fluidity: the solve did not converge")
    assert "What to try: a larger --max-iter (it was 1)" in err[-1]
    (path,) = out.glob("*.json")
    assert list(out.iterdir()) == [path]
    rec = json.loads(path.read_text())
    assert rec["success"] is False and rec["converged"] is False
    assert "no convergence in 1 iterations" in rec["message"]
    assert rec["iterations"] == len(rec["history"]) > 0
    assert rec["case_SI"]["d"] == rec["material"]["d"] > 1e-3  # SI units: 2.2 mm or 2 mm
    _provenance_ok(rec)
    assert f"wrote {path} (the record of the failed solve)" in cap.out
    assert path.stem.endswith("_failed")
    # the converged run of the same cell writes its result to the name without the suffix,
    # and a failed rerun leaves it in place
    assert main([*CELLS[sub], "--quiet", "--out", str(out)]) == 0
    good = out / path.name.replace("_failed", "")
    before = good.read_bytes()
    assert main([*CELLS[sub], "--max-iter", "1", "--quiet", "--out", str(out)]) == 1
    assert good.read_bytes() == before


def test_deep_failed_height_keeps_the_heights_before(tmp_path, capsys, monkeypatch):
    """The second of two heights fails: its record holds the first height's point, and the
    first height's .vtu is there."""
    import granular_fluidity.flows.height_sweeps as flows

    real = flows.solve_split_bottom
    calls = []

    @functools.wraps(real)
    def one_step_on_the_second(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            kw["options"] = dataclasses.replace(kw["options"], max_iter=1, coarse_levels=0)
        return real(*a, **kw)

    monkeypatch.setattr(flows, "solve_split_bottom", one_step_on_the_second)
    out = tmp_path / "o"
    argv = ["deep", "--Rs", "40", "--Ro", "60", "--H", "20", "30", *COARSE, "--quiet"]
    assert main([*argv, "--out", str(out)]) == 1
    capsys.readouterr()
    (path,) = out.glob("*.json")
    rec = json.loads(path.read_text())
    assert rec["success"] is False and rec["case_SI"]["H"] == pytest.approx(30e-3)
    assert [p["H_m"] for p in rec["points"]] == pytest.approx([20e-3])
    assert rec["points"][0]["converged"] is True
    assert [p.name for p in out.glob("*.vtu")] == ["deep_Rs40_d2.2_pnas2013_Ro60_h1_H20.vtu"]
    assert path.name == "deep_Rs40_d2.2_pnas2013_Ro60_h1_H20-30_failed.json"


def _case(tmp_path: Path, max_iter: int = 1, files: str = '["json", "png"]') -> Path:
    """The channel case file of tests/test_case_file.py with ``max_iter`` Newton steps and
    the output ``files``."""
    pytest.importorskip("gmsh")
    from test_case_file import CHANNEL

    text = CHANNEL.replace("max_iter = 60", f"max_iter = {max_iter}")
    path = tmp_path / "chan.toml"
    path.write_text(text.replace("[output]\n", f"[output]\nfiles = {files}\n"))
    return path


def test_run_failed_solve_leaves_its_record(tmp_path, capsys):
    """``run`` on a case file whose solve fails: exit status 1 with what to try (in the case
    file's terms), the record
    of the failed solve (with the material, the mesh and the case's tables) beside the case's
    JSON file (``<name>_failed.json``), and none of its other files."""
    assert main(["run", str(_case(tmp_path)), "--quiet"]) == 1
    cap = capsys.readouterr()
    (line,) = cap.err.splitlines()
    assert line.startswith("granular-fluidity: the solve did not converge")
    assert "What to try: a larger max_iter in [solve.options] (it was 1)" in line
    path = tmp_path / "results" / "chan_failed.json"
    assert list(path.parent.iterdir()) == [path]
    rec = json.loads(path.read_text())
    assert rec["success"] is False and rec["converged"] is False
    assert rec["iterations"] == len(rec["history"]) > 0
    assert rec["material"]["d"] == 0.0022 and rec["mesh"]["shape"] == "channel"
    assert rec["case"]["solve"]["options"]["max_iter"] == 1
    _provenance_ok(rec)
    assert f"wrote {path} (the record of the failed solve)" in cap.out


def test_run_failed_solve_without_json_writes_nothing(tmp_path, capsys):
    """A case that asks for no JSON file gets no record either."""
    assert main(["run", str(_case(tmp_path, files='["png"]')), "--quiet"]) == 1
    assert "wrote" not in capsys.readouterr().out
    assert not (tmp_path / "results").exists()


def test_run_summary_carries_the_provenance(tmp_path, capsys):
    assert main(["run", str(_case(tmp_path, max_iter=100)), "--quiet"]) == 0
    capsys.readouterr()
    rec = json.loads((tmp_path / "results" / "chan.json").read_text())
    assert rec["converged"] is True and rec["case"]["mesh"]["shape"] == "channel"
    _provenance_ok(rec)


# ------------------------------------------------------------------ file names
@pytest.mark.parametrize("sub", [*NAMED_FLAGS, "sweep"])
def test_defaults_give_the_plain_name(sub):
    labels = TABLE_NAMED_FLAGS if sub == "sweep" else NAMED_FLAGS[sub]
    assert cli_common.named_flags(build_parser().parse_args([sub]), labels) == ""


def test_named_flags_of_lists_and_materials():
    """A list flag is named by its values joined by "-", a material flag by its field name,
    each in the order of the labels and then of the material's fields."""
    args = build_parser().parse_args(
        ["sweep", "--A", "0.5", "--H", "11", "13", "--d", "2.2", "--Ro", "110"]
    )
    assert cli_common.named_flags(args, TABLE_NAMED_FLAGS) == "_d2.2_H11-13_Ro110_A0.5"


@pytest.mark.parametrize("sub", ["deep", "annular-shear", "linear-shear"])
def test_runs_of_different_cells_keep_their_files(sub, tmp_path, capsys):
    """Two runs into one directory that differ in the material's A write files of different
    names (each a JSON, a PNG, a .vtu; deep: one per height), each with its own material;
    the progress line says the iteration count once ("converged in N iterations")."""
    out = tmp_path / "o"
    base = [*CELLS[sub], "--quiet", "--out", str(out)]
    assert main(base) == 0
    first = capsys.readouterr().out
    assert main([*base, "--A", "0.96"]) == 0
    capsys.readouterr()
    (named,) = [p.name for p in out.glob("*_A0.96*.json")]
    (other,) = [p.name for p in out.glob("*.json") if p.name != named]
    assert len(list(out.glob("*.png"))) == 2 and len(list(out.glob("*.vtu"))) == 2
    assert json.loads((out / named).read_text())["material"]["A"] == 0.96
    plain = json.loads((out / other).read_text())
    assert plain["material"]["A"] != 0.96
    _provenance_ok(plain)
    (line,) = [ln for ln in first.splitlines() if "converged in" in ln]
    assert len(re.findall(r"\d+ (?:Newton )?iterations", line)) == 1, line
    assert "Newton iterations" not in line


def test_sweep_summary_named_by_its_table(tmp_path, capsys):
    """Two sweeps of different tables into one directory keep both summaries; the cases'
    files, named by their ids, are shared."""
    out = tmp_path / "sw"
    base = ["sweep", *COARSE, "--workers", "1", "--out", str(out)]
    assert main([*base, "--H", "11"]) == 0
    assert main([*base, "--H", "11", "13"]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in out.glob("sweep_*.json"))
    assert names == ["sweep_pnas2013_h1d_d2.2_H11-13.json", "sweep_pnas2013_h1d_d2.2_H11.json"]
    small = json.loads((out / names[1]).read_text())
    assert [r["H_m"] for r in small["records"]] == pytest.approx([11e-3])
    _provenance_ok(small)
    _provenance_ok(small["records"][0], last=False)  # the summary adds a key to each record
    assert len(list((out / "cases").glob("*.json"))) == 2
