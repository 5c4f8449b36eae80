"""Mutation check of the pointwise rheology and the weak forms, with mutmut 3.

Mutates ``granular_fluidity/model/rheology.py`` and ``granular_fluidity/fem/forms.py`` one change
at a time (an operator swapped, a constant changed, an argument dropped, ...) and runs a fast,
targeted test selection against each mutant. A mutant the tests do not notice "survives".
Every survivor is listed with its location, the mutation and its classification (the rules
in :data:`CLASSIFICATION` explain why it is equivalent or cannot matter; one no rule matches
is "unexplained").

The run happens in a scratch copy (a temporary folder, or ``--workdir``) of the package and
the tests as they are in the work tree: mutmut writes its mutated modules to ``mutants/``
inside that copy, so the source in the repository is never touched and other runs of the
tests are not affected. One worker (``--max-children 1``), one BLAS thread, and mutmut's
per-mutant CPU-time limit (15 x the tests' measured time + 1 s) for timeouts.

mutmut 3 leaves decorated functions alone. The skfem weak forms (``@LinearForm``,
``@BilinearForm``) and the ``@property`` / ``@cached_property`` methods of
``Discretization`` are decorated, so in the copy their decorator line is commented out (line
numbers unchanged) and the decorator is applied again at the end of the module; mutmut then
mutates their bodies like any other function.

mutmut runs against each mutant only the tests that reached the mutated function. Tests that
read a module-scoped fixture computed during an earlier test would be left out, so after
mutmut's stats run each function is given every test of the test modules that reached it
(:func:`_widen_stats`), and then every mutant is run.

Writes ``mutation.json`` (or ``<name>.json``, ``--name``) and a bar chart of killed /
survived / timed out per file (``<name>.png``) to benchmarks/results/.

Usage::

    pip install -e .[mutation]
    python benchmarks/bench_mutation.py                          # -> results/mutation.json
    python benchmarks/bench_mutation.py --name mutation_before   # another file name
    python benchmarks/bench_mutation.py --tests tests/test_rheology.py tests/test_mms.py
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FILES = ("granular_fluidity/model/rheology.py", "granular_fluidity/fem/forms.py")

#: The default test selection: the tests of the rheology and of the forms, all fast (about
#: 5 s together). tests/test_forms_properties.py is used when it exists.
TESTS = (
    "tests/test_rheology.py",
    "tests/test_rheology_cap.py",
    "tests/test_jacobian.py",
    "tests/test_assembly.py",
    "tests/test_mms.py",
    "tests/test_uniform_shear.py",
    "tests/test_forms_properties.py",
    "tests/test_schur.py::test_the_block_is_j_ss_less_half_the_term",
    # the pointwise tests of the functions added since (the sensitivities' parameter
    # derivatives, the rigid-limit start's local fluidity and linear system); the cell tests
    # of those modules take seconds each
    "tests/test_sensitivity.py::test_source_parameter_derivatives_central_differences",
    "tests/test_sensitivity.py::test_parameter_derivatives_limits_are_exact_and_quiet",
    "tests/test_sensitivity.py::test_parameter_derivatives_unknown_form_raises",
    "tests/test_rigid_limit_start.py::test_local_fluidity_is_the_homogeneous_solution",
    "tests/test_rigid_limit_start.py::test_local_fluidity_limits_are_zero_and_quiet",
    "tests/test_rigid_limit_start.py::test_uniform_local_fluidity_is_reproduced",
    "tests/test_rigid_limit_start.py::test_decay_into_a_rigid_region_is_the_exact_solution",
    "tests/test_rigid_limit_start.py::test_the_split_bottom_matrix_is_an_m_matrix",
)

#: Decorators mutmut skips; in the scratch copy they are re-applied at the end of the module.
REDECORATE = ("LinearForm", "BilinearForm", "property", "cached_property")

#: mutmut's status names -> the names of this benchmark.
STATUS = {
    "killed": "killed",
    "survived": "survived",
    "timeout": "timeout",
    "no tests": "no_tests",
    "suspicious": "suspicious",
    "segfault": "segfault",
    "caught by type check": "type_check",
    "skipped": "skipped",
    "check was interrupted by user": "interrupted",
    "not checked": "not_checked",
}

_WARN = (
    "np.errstate only decides whether numpy reports a floating-point event (a "
    "RuntimeWarning), never a value; "
)
_DTYPE = (
    "without dtype=float an integer or bool input stays integer until its first "
    "operation with a float parameter, which gives the same float64; only a float32 "
    "input would be evaluated in single precision, and the package only passes float64 "
    "quadrature-point arrays"
)
_RECOMPUTE = (
    "the state is recomputed from the same (u, s) instead of reusing the one passed "
    "in, which the callers build from that (u, s); only slower"
)

#: Why a survivor is harmless, as rules ``(function, old, new, class, why)``: a survivor of
#: ``function`` whose removed line contains ``old`` and whose added line contains ``new``
#: (regular expressions) gets ``class`` and ``why``. The classes: "equivalent" (no input
#: gives another result), "equivalent here" (results differ only for inputs the package never
#: produces, named in ``why``), "warning only" (same values; only whether numpy warns).
CLASSIFICATION = [
    (
        "g_loc",
        r"errstate\(divide=",
        r"errstate\((divide=None|invalid=)",
        "equivalent",
        (
            "no division by zero can happen in g_loc: the one division is excess / (b mu), and "
            "where mu = 0 the excess max(mu - mu_s, 0) is 0 too (0/0 is 'invalid', not 'divide'); "
            "_rate divides by rho_s d^2 > 0"
        ),
    ),
    (
        "(g_loc|dg_loc_dmu|source|source_over_g|source_over_g_magnitude|xi|inertial_number"
        "|ratio_cap_change|local_fluidity|g_loc_parameter_derivatives"
        "|source_over_g_parameter_derivatives)",
        r"asarray\(.*dtype=float",
        r"asarray\([^()]*, \)|dtype=None",
        "equivalent here",
        _DTYPE,
    ),
    (
        "_capped",
        r"np\.where\(pos, (den, 1\.0|K \* K \* g / \(safe \* safe\), 0\.0)\)",
        r"np\.where\(pos, (den, (?!1\.0)|K \* K \* g / \(safe \* safe\), (?!0\.0))",
        "equivalent",
        (
            "the fill values apply only where K g + g_loc = 0, i.e. g = g_loc = 0: 'safe' is "
            "then used only inside the where() calls that mask it, and w is multiplied by g_loc "
            "= 0 (in -d rho_K/ds) or, through the source, by dg_loc/dmu, which is 0 wherever "
            "g_loc = 0 (mu <= mu_s or P = 0)"
        ),
    ),
    (
        "local_fluidity",
        r"np\.broadcast\(num, den\)",
        r"np\.broadcast\((None, den|num, None|den|num, )\)",
        "equivalent",
        (
            "num = gamma_dot rate and den = mu_s rate + b gamma_dot are both built from "
            "gamma_dot and rate, so they have the same shape, which is the broadcast shape of "
            "either one alone or with None (a 0-d object)"
        ),
    ),
    (
        "g_loc_parameter_derivatives",
        r"above & \(P > 0\.0\)",
        r"above \| \(P > 0\.0\)|above & \(P >= 0\.0\)|np\.where\(P >= 0\.0, P|"
        r"np\.where\(P > 0\.0, P, 2\.0\)",
        "equivalent",
        (
            "the mask of dg_loc/dP: the points it adds (below mu_s, or P = 0) have g_loc = 0, "
            "so gl / (2 P') is 0 there whatever P' is; the inner where() only keeps P = 0 out "
            "of the denominator, and its value there is masked by the outer one (0/0 there "
            "with P >= 0 is silenced by the errstate)"
        ),
    ),
    (
        "rigid_limit_system",
        r"np\.all\(rows > 0\)",
        r"np\.all\(rows >= 0\)",
        "equivalent here",
        (
            "differs only if no row sum is negative and some is exactly 0. Linear and bilinear "
            "elements (and Q2) give positive row sums; P2's vertex rows sum to 0 only up to "
            "round-off on planar cells, and with the weight r of axisymmetric ones to "
            "(2 r_v - r_j - r_k) A / 60 per element, so both signs occur"
        ),
    ),
    (
        "dg_loc_dmu",
        r"mu > mat\.mu_s",
        r"mu >= mat\.mu_s",
        "equivalent here",
        (
            "differs only at mu = mu_s exactly, where g_loc has a kink (left derivative 0, right "
            "derivative sqrt(P/(rho_s d^2))/(b mu_s)): either one-sided value is a valid "
            "(sub)derivative, and every use (source, source_over_g) multiplies it by "
            "|mu - mu_s| = 0 there"
        ),
    ),
    (
        "inertial_number",
        r"errstate\(.*invalid=",
        r"invalid=None|errstate\(divide=\"ignore\", \)",
        "warning only",
        _WARN
        + (
            "'invalid' arises only for P < 0 (not produced: the pressure is hydrostatic plus "
            "a surcharge) or for 0 * inf at gamma_dot = 0 and P = 0, where the value is nan "
            "either way"
        ),
    ),
    (
        "quad_state",
        r"errstate\(over=",
        r"under=None|errstate\(over=\"ignore\", \)",
        "equivalent here",
        (
            "with under=None numpy's own setting applies, whose default is to ignore underflow: "
            "exp(s) underflows to 0 silently either way (it would differ only for a caller that "
            "made underflow an error with np.seterr)"
        ),
    ),
    (
        "quad_state",
        r"errstate\(over=",
        r"over=None|errstate\(under=",
        "warning only",
        _WARN
        + (
            "exp(s) overflows only for s > 709 (g > 1e308), reached at most by a rejected "
            "damping trial; the value (inf) is the same"
        ),
    ),
    (
        "(residual|residual_scale|jacobian)",
        r"if q is None else q",
        r"\(q is None\) or True",
        "equivalent",
        _RECOMPUTE,
    ),
    (
        "residual_scale",
        r"absolute=True",
        r"absolute=(None|False)|fmag\), \)",
        "equivalent here",
        (
            "the shape functions of the package's elements (Q1 quadrilaterals, P1 lines) are "
            "non-negative on their element, so int c |phi_i| = int c phi_i for every test "
            "function"
        ),
    ),
    (
        "_jacobian_terms",
        r"out=np\.zeros_like\(den\)",
        r"out=None|den, where=",
        "equivalent here",
        (
            "without out=zeros the factor speed / den is left uninitialised where den = 0. den = "
            "|grad u| g_e is 0 only where grad u = 0 exactly (g_e >= g_floor > 0), and there the "
            "factor multiplies grad u = 0: the term is 0 unless the uninitialised memory holds inf "
            "or nan (then the Jacobian would be nan, and "
            "test_jacobian_where_the_shear_rate_vanishes fails)"
        ),
    ),
    (
        "interpolation",
        r"b\.X\.shape\[-1\]",
        r"b\.X\.shape\[\+1\]",
        "equivalent",
        "b.X (the quadrature points on the reference element) is 2-D, so shape[+1] is shape[-1]",
    ),
    (
        "interpolation",
        r"shape=\(nel \* nq, b\.N\)",
        r"shape=None|cols\)\), \)",
        "equivalent here",
        (
            "without the shape scipy infers it from the largest row and column index: every "
            "quadrature point is a row, and every node belongs to an element (so is a column) on "
            "the package's meshes, which gives the same (nel * nq, N)"
        ),
    ),
    (
        "coupled_jacobian",
        r"np\.empty\(pat\.nnz \+ 1\)",
        r"np\.empty\(pat\.nnz \+ 2\)",
        "equivalent",
        (
            "one more scratch slot at the end of the buffer: the dropped (Dirichlet) entries go to "
            "slot nnz and only buf[:nnz] is used"
        ),
    ),
]


def _redecorate(path: Path) -> list[str]:
    """Comment out the decorators mutmut skips and re-apply them at the end of the module
    (line numbers unchanged). Returns the names of the functions concerned."""
    src = path.read_text()
    lines = src.split("\n")
    tail, names = [], []
    tree = ast.parse(src)

    def visit(body, owner=None):
        for node in body:
            if isinstance(node, ast.ClassDef) and owner is None:
                visit(node.body, node.name)
            elif isinstance(node, ast.FunctionDef) and len(node.decorator_list) == 1:
                dec = node.decorator_list[0]
                if not (isinstance(dec, ast.Name) and dec.id in REDECORATE):
                    continue
                ln = dec.lineno - 1
                assert lines[ln].strip() == "@" + dec.id, lines[ln]
                lines[ln] = lines[ln].replace(
                    "@" + dec.id, "# @" + dec.id + " (re-applied at the end)"
                )
                if owner is None:
                    tail.append(f"{node.name} = {dec.id}({node.name})")
                    names.append(node.name)
                else:
                    tail.extend(
                        [
                            f"_redecorated = {dec.id}({owner}.{node.name})",
                            "if hasattr(_redecorated, '__set_name__'):",
                            f"    _redecorated.__set_name__({owner}, {node.name!r})",
                            f"{owner}.{node.name} = _redecorated",
                        ]
                    )
                    names.append(f"{owner}.{node.name}")

    visit(tree.body)
    if tail:
        lines += ["", "# re-applied for the mutation run (bench_mutation.py)", *tail, ""]
        path.write_text("\n".join(lines))
    return names


def _prepare(work: Path, tests: list[str]) -> dict:
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    shutil.copytree(ROOT / "granular_fluidity", work / "granular_fluidity", ignore=ignore)
    shutil.copytree(ROOT / "tests", work / "tests", ignore=ignore)
    redecorated = {f: _redecorate(work / f) for f in FILES}
    cfg = ["[mutmut]", "source_paths = granular_fluidity", "only_mutate ="]
    cfg += [f"    {f}" for f in FILES]
    cfg += ["pytest_add_cli_args = -p no:cacheprovider -q", "pytest_add_cli_args_test_selection ="]
    cfg += [f"    {t}" for t in tests]
    (work / "setup.cfg").write_text("\n".join(cfg) + "\n")
    return redecorated


def _env() -> dict:
    env = dict(os.environ)
    env.update(
        {
            "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
            "MPLBACKEND": "Agg",
            "PYTHONDONTWRITEBYTECODE": "1",
        }
    )
    env.pop("MUTANT_UNDER_TEST", None)
    return env


def _mutmut(work: Path, *args: str, log=None) -> subprocess.CompletedProcess:
    exe = shutil.which("mutmut", path=str(Path(sys.executable).parent)) or "mutmut"
    return subprocess.run(
        [exe, *args],
        cwd=work,
        env=_env(),
        text=True,
        check=False,
        stdout=log if log else subprocess.PIPE,
        stderr=subprocess.STDOUT if log else subprocess.PIPE,
    )


def _widen_stats(work: Path) -> None:
    """Give every mutated function all the tests of each test module that reached it.

    mutmut runs against a mutant only the tests during which the mutated function was
    called. A module-scoped fixture (tests/test_assembly.py's ``case``, tests/test_mms.py's
    ``mms_errors``) is computed during the first test that uses it, so the tests that check
    its values later would never be run against mutants of what it calls (the reference skfem
    forms among them): false survivors. Widening the selection to whole test modules removes
    them."""
    path = work / "mutants" / "mutmut-stats.json"
    data = json.loads(path.read_text())
    by_module: dict[str, set] = {}
    for test in data["duration_by_test"]:
        by_module.setdefault(test.split("::")[0], set()).add(test)
    tbf = data["tests_by_mangled_function_name"]
    for func, tests in tbf.items():
        mods = {t.split("::")[0] for t in tests}
        tbf[func] = sorted(set().union(*(by_module.get(m, set()) for m in mods)) | set(tests))
    path.write_text(json.dumps(data, indent=1))


def _meta(work: Path, f: str) -> Path:
    return work / "mutants" / (f + ".meta")


def _reset_results(work: Path) -> None:
    for f in FILES:
        m = json.loads(_meta(work, f).read_text())
        m["exit_code_by_key"] = {k: None for k in m["exit_code_by_key"]}
        _meta(work, f).write_text(json.dumps(m))


_DIFFS = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
req = json.load(sys.stdin)
print(json.dumps({k: get_diff_for_mutant(k, path=p) for k, p in req.items()}))
"""


def _diffs(work: Path, mutants: dict[str, str]) -> dict[str, str]:
    """The unified diff of each mutant (mutant name -> source path), in one process."""
    if not mutants:
        return {}
    proc = subprocess.run(
        [sys.executable, "-c", _DIFFS],
        cwd=work,
        env=_env(),
        text=True,
        input=json.dumps(mutants),
        capture_output=True,
        check=False,
    )
    if proc.returncode == 0:
        return json.loads(proc.stdout)
    return {k: _mutmut(work, "show", k).stdout for k in mutants}  # slower, same answer


def _parse_name(mutant: str) -> tuple[str, str]:
    """``granular_fluidity.fem.forms.xǁDiscretizationǁN__mutmut_1`` -> (file,
    "Discretization.N")."""
    module, _, key = mutant.rpartition(".")
    key = key.rsplit("__mutmut_", 1)[0]
    func = ".".join(p for p in key.split("ǁ")[1:] if p) if "ǁ" in key else key[2:]
    return module.replace(".", "/") + ".py", func


def _classify(func: str, old: str, new: str) -> tuple[str, str]:
    for f, o, n, cls, why in CLASSIFICATION:
        if re.fullmatch(f, func.split(".")[-1]) and re.search(o, old) and re.search(n, new):
            return cls, why
    return "unexplained", ""


def _survivor(mutant: str, status: str, span, diff: str) -> dict:
    path, func = _parse_name(mutant)
    old = [
        ln[1:].strip()
        for ln in diff.splitlines()
        if ln.startswith("-") and not ln.startswith("---")
    ]
    new = [
        ln[1:].strip()
        for ln in diff.splitlines()
        if ln.startswith("+") and not ln.startswith("+++")
    ]
    o, n = " / ".join(old), " / ".join(new)
    cls, why = _classify(func, o, n)
    return {
        "mutant": mutant,
        "status": status,
        "file": path,
        "function": func,
        "line": span[0] if span else None,
        "column": span[1] if span else None,
        "original": o,
        "mutated": n,
        "classification": cls,
        "explanation": why,
    }


def _order(name: str) -> tuple[str, int]:
    head, _, n = name.rpartition("__mutmut_")
    return head, int(n)


def run(tests: list[str], work: Path, keep: bool) -> dict:
    from mutmut.stats import status_by_exit_code

    tests = [t for t in tests if (ROOT / t).exists() or "::" in t]
    redecorated = _prepare(work, tests)
    print(f"scratch copy: {work}\ntests: {' '.join(tests)}", flush=True)
    t0 = time.perf_counter()
    with open(work / "mutmut-run.log", "w") as log:
        # 1. generate the mutants and record which tests reach which function (mutmut needs
        #    some mutants to run: the first of each function of rheology.py, run again below)
        proc = _mutmut(
            work,
            "run",
            "--max-children",
            "1",
            "granular_fluidity.model.rheology.*__mutmut_1",
            log=log,
        )
        if proc.returncode == 0:
            _widen_stats(work)
            _reset_results(work)
            # 2. every mutant against the widened test selection
            proc = _mutmut(work, "run", "--max-children", "1", log=log)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (work / "mutmut-run.log").read_text()[-3000:]
        raise SystemExit(f"mutmut run failed (exit {proc.returncode}):\n{tail}")
    per_file = {}
    for f in FILES:
        meta = json.loads(_meta(work, f).read_text())
        codes = meta["exit_code_by_key"]
        spans = meta.get("source_span_by_key", {})
        status = {
            k: STATUS.get(status_by_exit_code[v], status_by_exit_code[v]) for k, v in codes.items()
        }
        counts = {
            s: sum(1 for v in status.values() if v == s) for s in sorted(set(STATUS.values()))
        }
        counts = {k: v for k, v in counts.items() if v or k in ("killed", "survived", "timeout")}
        tested = counts["killed"] + counts["survived"] + counts["timeout"]
        left = sorted((k for k, v in status.items() if v not in ("killed", "timeout")), key=_order)
        diffs = _diffs(work, {k: f for k in left})
        survivors = [_survivor(k, status[k], spans.get(k), diffs.get(k, "")) for k in left]
        per_file[f] = {
            "mutants": len(codes),
            **counts,
            "score": (counts["killed"] + counts["timeout"]) / tested if tested else None,
            "redecorated_functions": redecorated[f],
            "survivors": survivors,
        }
    total = {
        k: sum(p.get(k, 0) for p in per_file.values())
        for k in ("mutants", "killed", "survived", "timeout")
    }
    tested = total["killed"] + total["survived"] + total["timeout"]
    total["score"] = (total["killed"] + total["timeout"]) / tested if tested else None
    surv = [s for p in per_file.values() for s in p["survivors"]]
    total["survivors_by_class"] = {
        c: sum(1 for s in surv if s["classification"] == c)
        for c in sorted({s["classification"] for s in surv})
    }
    import mutmut

    out = {
        "benchmark": "mutation",
        "tool": f"mutmut {mutmut.__version__}",
        "files": list(FILES),
        "tests": tests,
        "max_children": 1,
        "test_attribution": "whole test modules (see _widen_stats)",
        "timeout": "mutmut's CPU-time limit per mutant: 2 x 15 x (measured time of its "
        "tests + 1 s)",
        "wall_time_s": round(wall, 1),
        "total": total,
        "per_file": per_file,
    }
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    return out


def plot(res: dict, path: Path) -> None:
    from granular_fluidity.plotting.axes import figure_grid

    fig, axes = figure_grid(1, 1, figsize=(6, 3.5))
    ax = axes[0, 0]
    names = [Path(f).name for f in res["per_file"]]
    bottom = [0] * len(names)
    for key, colour in (("killed", "tab:green"), ("timeout", "tab:blue"), ("survived", "tab:red")):
        vals = [p.get(key, 0) for p in res["per_file"].values()]
        ax.bar(names, vals, bottom=bottom, color=colour, label=key)
        for i, (b, v) in enumerate(zip(bottom, vals)):
            if v:
                ax.text(i, b + v / 2, str(v), ha="center", va="center", fontsize="small")
        bottom = [b + v for b, v in zip(bottom, vals)]
    ax.set_ylabel("mutants")
    t = res["total"]
    ax.set_title(
        f"{res['tool']}: {t['killed'] + t['timeout']} of "
        f"{t['killed'] + t['survived'] + t['timeout']} killed "
        f"({100 * t['score']:.1f}%), {res['wall_time_s']:.0f} s",
        fontsize="medium",
    )
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=120, bbox_inches="tight")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--tests",
        nargs="+",
        default=list(TESTS),
        help="test files (or node ids) to run against each mutant",
    )
    ap.add_argument("--name", default="mutation", help="output name (default mutation)")
    ap.add_argument("--out", default=None, help="output directory (default benchmarks/results)")
    ap.add_argument(
        "--workdir",
        default=None,
        help="scratch folder for the copy (default: a new temporary folder)",
    )
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy and mutants/")
    ap.add_argument(
        "--reclassify",
        metavar="JSON",
        help="only apply the current CLASSIFICATION to the survivors of a saved run",
    )
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    if args.reclassify:
        res = json.loads(Path(args.reclassify).read_text())
        surv = [s for p in res["per_file"].values() for s in p["survivors"]]
        for s in surv:
            s["classification"], s["explanation"] = _classify(
                s["function"], s["original"], s["mutated"]
            )
        res["total"]["survivors_by_class"] = {
            c: sum(1 for s in surv if s["classification"] == c)
            for c in sorted({s["classification"] for s in surv})
        }
        Path(args.reclassify).write_text(json.dumps(res, indent=1, ensure_ascii=False) + "\n")
        print(res["total"])
        return 0
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="gf-mutation-"))
    res = run(args.tests, work.resolve(), args.keep or args.workdir is not None)
    (out / f"{args.name}.json").write_text(json.dumps(res, indent=1, ensure_ascii=False) + "\n")
    plot(res, out / f"{args.name}.png")
    for f, p in res["per_file"].items():
        print(
            f"{f}: {p['mutants']} mutants, {p['killed']} killed, {p['survived']} survived, "
            f"{p['timeout']} timed out"
            + (f", score {100 * p['score']:.1f}%" if p["score"] is not None else "")
        )
        for s in p["survivors"]:
            print(
                f"  {s['file']}:{s['line']} {s['function']} [{s['classification']}]  "
                f"{s['original']}  ->  {s['mutated']}"
            )
    t = res["total"]
    print(
        f"total: {t['mutants']} mutants, score {100 * t['score']:.1f}%, survivors by class "
        f"{t['survivors_by_class']}, wall time {res['wall_time_s']:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
