"""Mutation check of the core: put one plausible bug at a time into the code that decides
where the aircraft goes and what it believes, run the tests that cover that module, and
count the bugs no test notices. Prints JSON (kill rate per module, the survivors).

    PYTHONPATH=. python tools/mutation_check.py [--modules gp,l1] [--per-module 40] [--seed 0]
                                                 [--workers 2] [--named] [--list] [--rerun OUT.json]

(docs/benchmarks.md, issue 17: `--per-module 12`, then `--rerun` of its output.)

Why a small driver and not mutmut or cosmic-ray (both well kept, both on PyPI): on this
project they cannot run in reasonable time on a shared 2-core machine. mutmut 3 mutates
every function of the package it is pointed at and maps mutants to tests from a first
instrumented run of the whole suite (3-6 min here, then slower under its trampolines),
and the HIL-run and tool tests start subprocesses (`python -m cosim`, tools/*.py) that import
the installed package, not its mutant copy; cosmic-ray runs one test command for a whole
session. Both generate every mutant of every line (some thousands over these modules,
at 2-30 s of targeted tests each, i.e. hours). This driver mutates only the modules of
issue 17, runs only the test files that pin each module, samples a fixed number of
mutants per module with a fixed seed, and stops each run at the first failing test.

Operators (AST, one change per mutant, on code only: never docstrings, strings,
f-strings, `raise` or `assert` statements, annotations, `__post_init__` input checks,
`__repr__`):
  const     a number c -> 2c (0 -> 1, 1 -> 2, -1 -> -2; an index 3 -> 6)
  arith     + <-> -, * <-> /, ** -> *
  square    x ** 2 -> x
  sqrt      sqrt(x) -> x  (math.sqrt, np.sqrt)
  compare   < <-> >, <= <-> >=, == <-> !=  (the sense of a test, not its boundary)
  sign      -x -> x
  swap      f(a, b, ...) -> f(b, a, ...) when the two first positional arguments differ
            (not for max, min, hypot, maximum, minimum, isinstance, zip: symmetric)
`--named` runs instead the seven hand-written bugs of issue 17 (the ones the suite missed
before), each against its tests, and names the test that fails.

A mutant is killed when its tests fail or time out (3 x the clean run + 20 s), and
survives when they pass. Each worker runs in its own copy of the repository (a temporary
directory) with the mutant written in; the working tree is never touched.
"""

from __future__ import annotations

import argparse
import ast
import itertools
import json
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# module key -> (file, functions to mutate or None for all, test files that pin it)
MODULES: dict[str, tuple[str, tuple[str, ...] | None, tuple[str, ...]]] = {
    "gp": ("cosim/onboard/locate/gp.py", None, ("tests/test_gp.py", "tests/test_acquisition.py",
                                                "tests/test_gp.py::test_mle_recovers_the_generating_hyperparameters")),
    "bayes": ("cosim/onboard/locate/bayes.py", None, ("tests/test_pinned_defaults.py", "tests/test_bayes.py")),
    "acquisition": ("cosim/onboard/locate/acquisition.py", None,
                    ("tests/test_pinned_formulas.py", "tests/test_acquisition.py", "tests/test_gp.py")),
    "planner": ("cosim/onboard/locate/planner.py", None, ("tests/test_pinned_defaults.py", "tests/test_planner.py")),
    "stop_rule": ("cosim/onboard/locate/stop_rule.py", None, ("tests/test_planner.py",)),
    "navfilter": ("cosim/onboard/navfilter.py", None, ("tests/test_pinned_formulas.py", "tests/test_navfilter.py")),
    "link_encoding": ("cosim/onboard/mavlink/link.py",
                      ("_home_amsl_m", "reposition", "upload_mission", "_home_of", "change_speed",
                       "set_message_interval"),
                      ("tests/test_link.py", "tests/test_command_frames.py")),
    "channel": ("cosim/sim/radio/channel.py",
                ("path_loss_db", "decode_probability", "reported_rssi_dbm", "_as_points",
                 "shadowing_db", "mean_power_dbm", "receive"),
                ("tests/test_pinned_formulas.py", "tests/test_radio.py")),
    "l1": ("cosim/sim/flight/l1.py", None, ("tests/test_pinned_formulas.py", "tests/test_l1.py")),
    "tecs": ("cosim/sim/flight/tecs.py", None, ("tests/test_pinned_formulas.py", "tests/test_tecs.py")),
}

# The seven bugs issue 17 found the suite blind to: (name, file, text, replacement, tests).
NAMED: list[tuple[str, str, str, str, tuple[str, ...]]] = [
    ("channel: no 1 m clamp of the path-loss distance", "cosim/sim/radio/channel.py",
     "np.maximum(d_m, 1.0)", "np.maximum(d_m, 1e-3)", ("tests/test_pinned_formulas.py",)),
    ("channel: decode on the mean power, not the faded one", "cosim/sim/radio/channel.py",
     "decode_probability(power, p.sensitivity_dbm", "decode_probability(mean, p.sensitivity_dbm",
     ("tests/test_pinned_formulas.py",)),
    ("navfilter: R from sigma, not sigma^2", "cosim/onboard/navfilter.py",
     "[pos_sigma_m**2] * 3", "[pos_sigma_m] * 3", ("tests/test_pinned_formulas.py",)),
    ("navfilter: acceleration variance not squared", "cosim/onboard/navfilter.py",
     "var=self.accel_noise_mps2**2", "var=self.accel_noise_mps2", ("tests/test_pinned_formulas.py",)),
    ("l1: gain 4 zeta, not 4 zeta^2", "cosim/sim/flight/l1.py",
     "k_l1 = 4.0 * damping * damping", "k_l1 = 4.0 * damping", ("tests/test_pinned_formulas.py",)),
    ("l1: overshoot guard ten times too late", "cosim/sim/flight/l1.py",
     "ab_len + 3.0 * vg", "ab_len + 30.0 * vg", ("tests/test_pinned_formulas.py",)),
    ("link: PX4 DO_ORBIT altitude relative to home, not AMSL", "cosim/onboard/mavlink/link.py",
     "x, y, self._home_amsl_m() + relative_alt_m)", "x, y, relative_alt_m)",
     ("tests/test_command_frames.py", "tests/test_link.py")),
]

_SYMMETRIC = {"max", "min", "hypot", "maximum", "minimum", "isinstance", "zip", "fmax", "fmin", "logaddexp"}
_SKIP_FUNCS = {"__post_init__", "__repr__", "__str__"}


@dataclass(frozen=True)
class Mutant:
    module: str
    path: str
    line: int
    op: str
    before: str
    after: str
    start: tuple[int, int]  # (line, col) of the replaced span, 1-based line
    end: tuple[int, int]

    def label(self) -> str:
        return f"{self.path}:{self.line}:{self.start[1]} [{self.op}] {self.before} -> {self.after}"

    def short_label(self) -> str:  # without the column (the first runs' labels)
        return f"{self.path}:{self.line} [{self.op}] {self.before} -> {self.after}"


class _Finder(ast.NodeVisitor):
    """Collects mutants in the functions of interest, skipping non-code."""

    def __init__(self, source: str, functions):
        self.source = source
        self.functions = functions
        self.out: list[tuple[ast.AST, str, str]] = []  # (node, op, replacement text)
        self._in_scope = functions is None
        self._docstrings: set[int] = set()

    # -- scope ---------------------------------------------------------------
    def _visit_def(self, node):
        if node.name in _SKIP_FUNCS:
            return
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            self._docstrings.add(id(body[0].value))
        was = self._in_scope
        if self.functions is not None and node.name in self.functions:
            self._in_scope = True
        for default in node.args.defaults + [d for d in node.args.kw_defaults if d is not None]:
            self.visit(default)
        for stmt in body:
            self.visit(stmt)
        self._in_scope = was

    visit_FunctionDef = visit_AsyncFunctionDef = _visit_def

    def visit_ClassDef(self, node):
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign):  # dataclass fields: defaults are code, annotations are not
                if stmt.value is not None:
                    self.visit(stmt.value)
            else:
                self.visit(stmt)

    def visit_AnnAssign(self, node):
        if node.value is not None:
            self.visit(node.value)

    def visit_Raise(self, node):
        return

    def visit_Assert(self, node):
        return

    def visit_JoinedStr(self, node):
        return

    def visit_Import(self, node):
        return

    visit_ImportFrom = visit_Import

    # -- operators -------------------------------------------------------------
    def _add(self, node, op, new_node):
        if self._in_scope:
            self.out.append((node, op, "(" + ast.unparse(new_node) + ")"))

    def visit_Constant(self, node):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)) or id(node) in self._docstrings:
            return
        new = 1 if v == 0 else v * 2
        self._add(node, "const", ast.Constant(type(v)(new)))

    def visit_BinOp(self, node):
        swaps = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult}
        t = type(node.op)
        is_text = isinstance(node.left, ast.JoinedStr) or (isinstance(node.left, ast.Constant)
                                                           and isinstance(node.left.value, str))
        if t in swaps and not is_text:
            self._add(node, "arith", ast.BinOp(node.left, swaps[t](), node.right))
        if t is ast.Pow and isinstance(node.right, ast.Constant) and node.right.value == 2:
            self._add(node, "square", node.left)
        self.generic_visit(node)

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.USub) and not isinstance(node.operand, ast.Constant):
            self._add(node, "sign", node.operand)
        self.generic_visit(node)

    def visit_Compare(self, node):
        flips = {ast.Lt: ast.Gt, ast.Gt: ast.Lt, ast.LtE: ast.GtE, ast.GtE: ast.LtE, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq}
        for i, op in enumerate(node.ops):
            if type(op) in flips:
                ops = list(node.ops)
                ops[i] = flips[type(op)]()
                self._add(node, "compare", ast.Compare(node.left, ops, node.comparators))
        self.generic_visit(node)

    def visit_Call(self, node):
        name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
        if name == "sqrt" and len(node.args) == 1:
            self._add(node, "sqrt", node.args[0])
        pos = [a for a in node.args if not isinstance(a, ast.Starred)]
        if (len(pos) >= 2 and len(pos) == len(node.args) and name not in _SYMMETRIC
                and ast.dump(pos[0]) != ast.dump(pos[1])):
            args = [pos[1], pos[0]] + pos[2:]
            self._add(node, "swap", ast.Call(node.func, args, node.keywords))
        self.generic_visit(node)


def find_mutants(module: str) -> list[Mutant]:
    path, functions, _ = MODULES[module]
    source = (REPO / path).read_text()
    finder = _Finder(source, functions)
    finder.visit(ast.parse(source))
    lines = source.splitlines(keepends=True)
    out = []
    for node, op, text in finder.out:
        before = ast.get_source_segment(source, node) or ""
        m = Mutant(module, path, node.lineno, op, " ".join(before.split())[:80], text[1:-1][:80],
                   (node.lineno, node.col_offset), (node.end_lineno, node.end_col_offset))
        mutated = apply(source, lines, m, text)
        try:
            ast.parse(mutated)
        except SyntaxError:
            continue
        out.append((m, text))
    return out


def apply(source: str, lines: list[str], m: Mutant, text: str) -> str:
    """The source with the span of m replaced by text (columns are UTF-8 byte offsets)."""
    def offset(line, col):
        return sum(len(l) for l in lines[:line - 1]) + len(lines[line - 1].encode()[:col].decode())
    a, b = offset(*m.start), offset(*m.end)
    return source[:a] + text + source[b:]


# -- running -------------------------------------------------------------------

def _copy_repo(dst: Path) -> None:
    ignore = shutil.ignore_patterns(".git", ".venv", "runs", "__pycache__", "*.egg-info", ".pytest_cache",
                                    ".hypothesis", "mutants")
    shutil.copytree(REPO, dst, ignore=ignore, dirs_exist_ok=True)


_RUNNING: set[subprocess.Popen] = set()  # the test runs in flight (ended on SIGTERM)


def _pytest(workdir: Path, tests, timeout_s: float) -> tuple[str, float, str]:
    env = dict(os.environ, PYTHONPATH=str(workdir), PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    tests = [t for t in tests if (workdir / t.split("::")[0]).exists()]
    # A test named after its own file (file::name) runs last: it is slow, and most mutants
    # fail a quicker test first (-x stops there).
    last = [t for t in tests if "::" in t]
    first = [t for t in tests if "::" not in t]
    deselect = [a for t in last for a in ("--deselect", t)]
    base = ["nice", "-n", "10", sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
            "--timeout", str(int(timeout_s) + 5)]
    cmd = base + deselect + first
    if last:  # the quick tests first, then (only if they pass) the slow ones
        cmd = ["sh", "-c", " ".join(cmd) + " && " + " ".join(base + last)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)  # its own group: a timeout ends all of it
    _RUNNING.add(proc)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return "timeout", time.perf_counter() - t0, ""
    finally:
        _RUNNING.discard(proc)
    dt = time.perf_counter() - t0
    failed = [l.split(" ")[1] for l in out.splitlines() if l.startswith(("FAILED ", "ERROR "))]
    return ("passed" if proc.returncode == 0 else "failed"), dt, (failed[0] if failed else out[-300:])


class Worker:
    def __init__(self, root: Path):
        self.root = root
        _copy_repo(root)

    def run(self, path: str, mutated: str, tests, timeout_s: float):
        target = self.root / path
        original = target.read_text()
        target.write_text(mutated)
        try:
            return _pytest(self.root, tests, timeout_s)
        finally:
            target.write_text(original)


def _pool(n: int, tmp: Path) -> list[Worker]:
    return [Worker(tmp / f"w{i}") for i in range(n)]


def _on_workers(workers: list[Worker], jobs: list, fn) -> list:
    """fn(worker, job) for each job; worker w takes jobs w, w + n, ... so that a worker's
    copy of the repository is never used by two threads at once. Results in job order."""
    n = len(workers)
    with ThreadPoolExecutor(n) as ex:
        futures = [ex.submit(lambda w: [fn(workers[w], job) for job in jobs[w::n]], w) for w in range(n)]
        per_worker = [f.result() for f in futures]
    out = [None] * len(jobs)
    for w, results in enumerate(per_worker):
        out[w::n] = results
    return out


def run_named(workers: list[Worker]) -> dict:
    jobs = []
    for name, path, old, new, tests in NAMED:
        source = (REPO / path).read_text()
        if source.count(old) != 1:
            jobs.append((name, None, f"text {old!r} found {source.count(old)} times in {path}"))
            continue
        jobs.append((name, (path, source.replace(old, new), tests), None))

    def go(worker, job):
        name, spec, error = job
        if spec is None:
            return {"mutation": name, "result": "not applied", "detail": error}
        status, dt, detail = worker.run(*spec, timeout_s=600)
        return {"mutation": name, "result": "killed" if status != "passed" else "SURVIVED",
                "failing_test": detail if status == "failed" else status, "seconds": round(dt, 1)}
    results = _on_workers(workers, jobs, go)
    return {"named_mutations": results, "killed": sum(r["result"] == "killed" for r in results),
            "total": len(results)}


def run_modules(workers: list[Worker], modules, per_module: int, seed: int, only: set[str] | None = None) -> dict:
    queue = []
    baseline = {}
    for key in modules:
        path, _, tests = MODULES[key]
        mutants = find_mutants(key)
        rng = random.Random(f"{seed}:{key}")
        chosen = sorted(rng.sample(mutants, min(per_module, len(mutants))), key=lambda mt: mt[0].line) \
            if per_module > 0 else mutants
        if only is not None:  # --rerun: these mutants only (labels of an earlier run's survivors)
            chosen = [mt for mt in mutants if mt[0].label() in only or mt[0].short_label() in only]
            if not chosen:
                continue
        baseline[key] = {"n_mutants": len(mutants), "sampled": len(chosen)}
        queue.append((key, path, tests, chosen))
    # The unmutated code first: its tests must pass, and their time sets each mutant's timeout.
    clean = _on_workers(workers, queue, lambda w, job: w.run(job[1], (REPO / job[1]).read_text(), job[2], 900))
    jobs = []
    for (key, path, tests, chosen), (status, dt, detail) in zip(queue, clean):
        if status != "passed":
            raise SystemExit(f"mutation_check: the clean tests of {key} do not pass ({detail}): fix them first")
        baseline[key]["clean_run_s"] = round(dt, 1)
        source = (REPO / path).read_text()
        lines = source.splitlines(keepends=True)
        jobs.append([(m, apply(source, lines, m, text), tests, 3.0 * dt + 20.0) for m, text in chosen])
    # Round robin over the modules: an interrupted run has seen every module alike.
    jobs = [job for group in itertools.zip_longest(*jobs) for job in group if job is not None]

    def go(worker, job):
        m, mutated, tests, timeout_s = job
        status, dt, detail = worker.run(m.path, mutated, tests, timeout_s)
        print(f"{status:8s} {dt:6.1f} s  {m.label()}  {detail if status == 'failed' else ''}",
              file=sys.stderr, flush=True)
        return m, status, dt, detail
    results = _on_workers(workers, jobs, go)
    per_module = {}
    for key in (k for k in modules if k in baseline):
        rs = [r for r in results if r[0].module == key]
        killed = [r for r in rs if r[1] != "passed"]
        per_module[key] = dict(baseline[key], killed=len(killed), survived=len(rs) - len(killed),
                               kill_rate=round(len(killed) / len(rs), 3) if rs else None,
                               survivors=sorted(r[0].label() for r in rs if r[1] == "passed"))
    total = len(results)
    killed = sum(r[1] != "passed" for r in results)
    return {"modules": per_module, "total_mutants": total, "killed": killed,
            "kill_rate": round(killed / total, 3) if total else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", default=",".join(MODULES), help="comma-separated keys of MODULES")
    ap.add_argument("--per-module", type=int, default=40, help="mutants sampled per module (0 = all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--named", action="store_true", help="run the seven bugs of issue 17 instead")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--rerun", metavar="JSON", help="run only the survivors listed in an earlier run's output")
    args = ap.parse_args(argv)
    modules = [m for m in args.modules.split(",") if m]
    unknown = [m for m in modules if m not in MODULES]
    if unknown:
        print(f"mutation_check: unknown module(s) {', '.join(unknown)}; known: {', '.join(MODULES)}", file=sys.stderr)
        return 2
    if args.list:
        for key in modules:
            for m, _ in find_mutants(key):
                print(m.label())
        return 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mutation_check_") as tmp:
        def stop(*_):  # kill PID: end the test runs in flight and remove the workers' copies
            for proc in list(_RUNNING):
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(tmp, ignore_errors=True)
            os._exit(1)
        signal.signal(signal.SIGTERM, stop)
        workers = _pool(max(1, args.workers), Path(tmp))
        only = None
        if args.rerun:
            try:
                earlier = json.loads(Path(args.rerun).read_text())
                only = {label for m in earlier["modules"].values() for label in m["survivors"]}
            except (OSError, ValueError, KeyError, TypeError) as exc:
                print(f"mutation_check: --rerun {args.rerun}: not an earlier run's JSON ({exc})", file=sys.stderr)
                return 2
        out = run_named(workers) if args.named else run_modules(workers, modules, args.per_module, args.seed, only)
    out.update(wall_s=round(time.perf_counter() - t0, 1), workers=args.workers, seed=args.seed,
               per_module_sample=args.per_module, machine=f"{platform.node()} {os.cpu_count()} cpu",
               date=time.strftime("%Y-%m-%d", time.gmtime()))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
