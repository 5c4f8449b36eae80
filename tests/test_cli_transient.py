"""The ``transient`` subcommand: the flow in time of a split-bottom cell from the command line
(coarse cells, h = d, short runs).

* its record holds what :func:`transient_split_bottom` returns for the same inputs (mm and
  the save interval converted), and its file is named by the inputs;
* the stopping protocol brings the steady flow to rest;
* a run that fails leaves its record; a checkpointed run resumed gives the same record;
* bad flags are refused (exit status 2).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from granular_fluidity.cli.main import main
from granular_fluidity.flows.transient import transient_split_bottom

COARSE = ["--H", "20", "--d", "1.2", "--h-over-d", "1", "--quiet"]


def test_the_record_is_that_of_transient_split_bottom(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["transient", *COARSE, "--t-end", "0.004", "--save-every", "0.002"]
    assert main([*argv, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    rec = json.loads((out / "transient_split_bottom_d1.2_H20_t0.004_h1.json").read_text())
    ref = transient_split_bottom(20e-3, 1.2e-3, 0.004, h=1.2e-3, save_times=[0.002, 0.004])
    assert rec["t_s"] == ref.t.tolist() == [0.0, 0.002, 0.004]
    np.testing.assert_array_equal(rec["u"], ref.u)
    np.testing.assert_array_equal(rec["s"], ref.s)
    assert rec["success"] is True and rec["case_SI"]["protocol"] == "start-up"
    assert rec["kinetic_energy_J"] == ref.kinetic_energy().tolist()
    assert rec["material"]["d"] == 1.2e-3 and "commit" in rec
    assert "reached t_end = 0.004 s" in text
    # beside the record: the archive of the states and the two figures; no VTU series
    stem = "transient_split_bottom_d1.2_H20_t0.004_h1"
    np.testing.assert_array_equal(np.load(out / f"{stem}.npz")["u"], ref.u)
    assert (out / f"{stem}_torque.png").is_file() and (out / f"{stem}_profiles.png").is_file()
    assert not list(out.glob("*.pvd"))
    assert main([*argv, "--out", str(out), "--vtu-series"]) == 0
    assert len(list(out.glob(f"{stem}_*.vtu"))) == 3 and (out / f"{stem}.pvd").is_file()


def test_stopping_brings_the_flow_to_rest(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["transient", *COARSE, "--protocol", "stop", "--t-end", "0.01", "--out", str(out)]
    assert main(argv) == 0
    rec = json.loads((out / "transient_split_bottom_d1.2_H20_t0.01_stop_h1.json").read_text())
    ke, t = np.array(rec["kinetic_energy_J"]), np.array(rec["t_s"])
    # the rates fall to 0 over 1 ms: the kinetic energy of the steady flow falls by many
    # decades, and after the ramp it only falls
    assert rec["success"] and ke[0] > 0 and ke[-1] < 1e-8 * ke[0]
    after = ke[t >= 1e-3]
    assert np.all(np.diff(after) <= 1e-8 * ke[0])


def test_a_failed_run_leaves_its_record(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["transient", *COARSE, "--t-end", "0.001", "--until-steady", "--out", str(out)]
    assert main(argv) == 1
    assert "not steady by t_end" in capsys.readouterr().err
    name = "transient_split_bottom_d1.2_H20_t0.001_steady1_h1_failed.json"
    rec = json.loads((out / name).read_text())
    assert rec["success"] is False and rec["case_SI"]["t_end"] == 0.001


def test_checkpoint_and_resume(tmp_path, capsys):
    """A run stopped by --max-steps (exit status 1) and resumed from its checkpoint takes the
    steps of the run never stopped: the same record, bit for bit (see
    tests/test_transient_checkpoint.py)."""
    ck = tmp_path / "run.npz"
    argv = ["transient", *COARSE, "--out", str(tmp_path / "o"), "--t-end", "0.002"]
    assert main([*argv, "--max-steps", "60", "--checkpoint", str(ck)]) == 1
    assert "max_steps = 60" in capsys.readouterr().err
    assert main([*argv, "--resume", str(ck)]) == 0
    resumed = json.loads(
        (tmp_path / "o" / "transient_split_bottom_d1.2_H20_t0.002_h1.json").read_text()
    )
    assert main([*argv, "--out", str(tmp_path / "ref")]) == 0
    ref = json.loads(
        (tmp_path / "ref" / "transient_split_bottom_d1.2_H20_t0.002_h1.json").read_text()
    )
    assert resumed["t_s"] == ref["t_s"] and resumed["u"] == ref["u"] and resumed["s"] == ref["s"]
    # a checkpoint of another cell is refused
    capsys.readouterr()
    assert main([*argv, "--H", "15", "--resume", str(ck)]) == 2
    assert "another problem" in capsys.readouterr().err


@pytest.mark.parametrize(
    "flags", [["--t-end", "0"], ["--t-end", "x"], ["--save-every", "0.1", "--save-times", "0.1"]]
)
def test_bad_flags(flags, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["transient", *flags, "--out", str(tmp_path / "o")])
    assert info.value.code == 2
    assert not (tmp_path / "o").exists()


def test_an_impulsive_stop(tmp_path, capsys):
    """``--stop-time 0``: every rate 0 at once; the kinetic energy falls."""
    out = tmp_path / "o"
    argv = ["transient", *COARSE, "--protocol", "stop", "--stop-time", "0", "--t-end", "0.002"]
    assert main([*argv, "--out", str(out)]) == 0
    rec = json.loads(
        (out / "transient_split_bottom_d1.2_H20_t0.002_stop_h1_stop0.json").read_text()
    )
    ke = np.array(rec["kinetic_energy_J"])
    assert rec["success"] and ke[-1] < 0.1 * ke[0]
