"""The README's front page: it opens with the two commands, and the output it quotes is what
the first command prints today (the same solve, through the API and the summary it prints), so
that a change of the numbers fails here until the README is regenerated."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from granular_fluidity import solve_split_bottom

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _quoted_block() -> list[str]:
    blocks = re.findall(r"```\n(annular cell.*?)```", README, flags=re.S)
    assert len(blocks) == 1, "the README quotes one output block"
    return blocks[0].strip().splitlines()


def test_it_opens_with_the_two_commands():
    first = re.search(r"```bash\n(.*?)```", README, flags=re.S)
    assert first is not None
    assert first.group(1).strip().splitlines() == [
        "pip install . && granular-fluidity split-bottom --out out",
        'pip install ".[test]" && python -m pytest tests',
    ]
    assert README.index("```bash") < README.index("## ")  # before any section
    assert len(README.splitlines()) <= 130


@pytest.fixture(scope="module")
def default_cell():
    return solve_split_bottom(H=20e-3, d=1.2e-3)


def test_the_quoted_output_is_what_the_solve_prints(default_cell):
    lines = _quoted_block()
    printed = default_cell.summary().splitlines()
    for key in ("annular cell", "mesh:", "R_c =", "torque on rotating part"):
        (quoted,) = [ln for ln in lines if ln.startswith(key)]
        (now,) = [ln for ln in printed if ln.startswith(key)]
        assert quoted == now
    # the solver line: the same steps (its time is the run's)
    (quoted,) = [ln for ln in lines if ln.startswith("solver:")]
    (now,) = [ln for ln in printed if ln.startswith("solver:")]
    strip = re.compile(r", [0-9.]+ s$")
    assert strip.sub("", quoted) == strip.sub("", now)
