"""Mutation score of one module against its own tests (mutmut 3): killed / survived / timed out, the score
(killed + timed out over all mutants), the surviving mutants, and which of them are known equivalents (with why).

    pip install -e ".[mutation]"
    nice -n 10 python benchmarks/mutation.py bridge/safety.py [--tests tests/bridge/test_safety.py ...]
        [--max-children 1] [--workdir DIR] [--keep] [--diffs] [--timeout-multiplier 1.5] [--timeout-constant 10]
        [--workdir DIR --rerun-timeouts]

The module is a path (bridge/safety.py) or a dotted name (bridge.safety); without --tests its test files are
taken from TESTS below. Several modules may be named: they are mutated in one run, counted per module and in
total. The run happens in a scratch copy of the repository (a temporary folder, or --workdir), so the checkout
gets no mutants/ folder and no mutmut configuration; the copy is deleted afterwards unless --keep.

Equivalent mutants (a change no test can observe because the behaviour is the same) are listed in
benchmarks/mutation_equivalent.toml as [[equivalent]] tables: `function` (mutmut's name of the function,
without the __mutmut_N suffix), `original` and `mutated` (the source line the mutant changes and its mutated
form, stripped) and `reason`. A survivor whose diff matches one is printed as equivalent with its reason (the
match is by content, so it survives mutmut renumbering the mutants); the others are printed as unexplained. The score counts
every mutant (equivalents are not taken out of it).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT_FILE = Path(__file__).resolve().with_name("mutation_equivalent.toml")

# each module's own tests (the files whose failures are meant to pin it)
TESTS = {
    "bridge/safety.py": ["tests/bridge/test_safety.py"],
    "bridge/imu_protocol.py": ["tests/bridge/test_imu_protocol.py"],
    "bridge/imu_clock.py": ["tests/bridge/test_imu_protocol.py"],
    "bridge/rtde/codec.py": ["tests/bridge/rtde/test_codec.py"],
    "twin/model/planner.py": ["tests/model/test_planner.py"],
    "twin/control/supervision.py": ["tests/control/test_supervision.py"],
    "twin/control/workspace.py": ["tests/control/test_workspace.py"],
    "bridge/preflight.py": ["tests/bridge/test_preflight.py"],
}
# what the scratch copy holds (the packages the tests import, the test tree, pytest's configuration)
COPY = ["twin", "bridge", "scripts", "urdf", "tests", "pytest.ini", "setup.py"]
SOURCE_DIRS = ["twin", "bridge", "scripts", "urdf"]

STATUS_KILLED = "killed"
STATUS_SURVIVED = "survived"
STATUS_TIMEOUT = "timeout"


def module_path(name: str) -> str:
    p = name.strip()
    if not p.endswith(".py"):
        p = p.replace(".", "/") + ".py"
    if not (ROOT / p).is_file():
        raise SystemExit(f"mutation.py: no module {name!r} (looked for {p})")
    return p


def dotted(path: str) -> str:
    return path[:-3].replace("/", ".")


def load_equivalents() -> list[dict]:
    if not EQUIVALENT_FILE.exists():
        return []
    data = tomllib.loads(EQUIVALENT_FILE.read_text())
    out = data.get("equivalent", [])
    for e in out:
        for k in ("function", "original", "mutated", "reason"):
            if not isinstance(e.get(k), str) or not e[k].strip():
                raise SystemExit(f"{EQUIVALENT_FILE.name}: every [[equivalent]] needs a non-empty {k!r}: {e!r}")
    return out


def timeout_lines(multiplier: float, constant: float) -> list[str]:
    # mutmut stops a mutant's test run at (its tests' time in the stats run + constant) x multiplier seconds of
    # wall clock (and twice that of CPU) and counts it "timed out". Its defaults (1 s, x 15) let an endless
    # loop hold a worker for minutes; x 1 with 1 s stops honest runs on a loaded machine (a 3 ms test takes
    # ~1.1 s to run in a fresh worker). 10 s x 1.5 leaves honest runs 3x room and caps a hang at ~15 s + 1.5x.
    return [f"timeout_multiplier = {multiplier}", f"timeout_constant = {constant}"]


def prepare(work: Path, modules: list[str], tests: list[str], timeout: list[str]) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis", "mutants")
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, work / name, ignore=ignore, dirs_exist_ok=True)
        elif src.is_file():
            shutil.copy2(src, work / name)
    lines = ["[mutmut]", "source_paths ="]
    lines += [f"    {d}" for d in SOURCE_DIRS]
    lines += ["only_mutate ="] + [f"    {m}" for m in modules]
    lines += ["also_copy =", "    pytest.ini", "    setup.py"]
    lines += ["pytest_add_cli_args_test_selection ="] + [f"    {t}" for t in tests]
    lines += ["pytest_add_cli_args =", "    -q", "    -p", "    no:randomly"]
    lines += timeout
    (work / "setup.cfg").write_text("\n".join(lines) + "\n")
    # made now: a PYTHONPATH entry that does not exist when the interpreter starts is cached as unusable,
    # and the imports would then fall through to the installed (unmutated) package
    (work / "mutants").mkdir(exist_ok=True)


def mutmut(work: Path, *args: str, capture: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(work / "mutants")  # subprocesses started by tests import the mutated tree too
    env.pop("MUTANT_UNDER_TEST", None)
    return subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=work, env=env, text=True,
                          capture_output=capture)


_RESULT = re.compile(r"^\s*(\S+): (.+)$")


def results(work: Path) -> dict[str, str]:
    r = mutmut(work, "results", "--all", "true")
    if r.returncode != 0:
        raise SystemExit(f"mutmut results failed:\n{r.stdout}\n{r.stderr}")
    out = {}
    for line in r.stdout.splitlines():
        m = _RESULT.match(line)
        if m and "__mutmut_" in m.group(1):
            out[m.group(1)] = m.group(2).strip()
    return out


_DIFFS = """
import sys
from mutmut.mutation.diff_apply import find_mutant, get_diff_for_mutant
for name in sys.argv[1:]:
    m = find_mutant(name)
    print("\\0" + name)
    print(get_diff_for_mutant(name, path=m.path))
"""


def diffs_of(work: Path, names: list[str]) -> dict[str, str]:
    """Each mutant's diff against the original, from one mutmut process (`mutmut show` per mutant is slow)."""
    if not names:
        return {}
    env = dict(os.environ)
    env.pop("MUTANT_UNDER_TEST", None)
    r = subprocess.run([sys.executable, "-c", _DIFFS, *names], cwd=work, env=env, text=True, capture_output=True)
    if r.returncode != 0:
        raise SystemExit(f"reading the mutants' diffs failed:\n{r.stderr[-3000:]}")
    out = {}
    for block in r.stdout.split("\0")[1:]:
        name, _, diff = block.partition("\n")
        out[name] = diff
    return out


def mutated_lines(diff: str) -> list[str]:
    return [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]


def original_lines(diff: str) -> list[str]:
    return [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("-") and not ln.startswith("---")]


def function_of(name: str) -> str:
    return name.split("__mutmut_")[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="+", help="module path (bridge/safety.py) or dotted name (bridge.safety)")
    ap.add_argument("--tests", nargs="+", help="test files (default: the module's own, see TESTS)")
    ap.add_argument("--max-children", type=int, default=1, help="parallel mutant runs (default 1)")
    ap.add_argument("--workdir", type=Path, help="scratch copy here (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy (mutmut browse / show there)")
    ap.add_argument("--diffs", action="store_true", help="print each unexplained survivor's diff")
    ap.add_argument("--timeout-multiplier", type=float, default=1.5,
                    help="time limit per mutant: (its tests' time + constant) x this, wall seconds (default 1.5)")
    ap.add_argument("--timeout-constant", type=float, default=10.0, help="see --timeout-multiplier (default 10 s)")
    ap.add_argument("--rerun-timeouts", action="store_true",
                    help="with --workdir of an earlier run: run its timed-out mutants again under the current "
                         "limits (a killed or surviving mutant does not depend on them), then report")
    a = ap.parse_args(argv)

    modules = [module_path(m) for m in a.modules]
    tests = a.tests or sorted({t for m in modules for t in TESTS.get(m, [])})
    if not tests:
        raise SystemExit(f"mutation.py: no tests known for {modules}; pass --tests")
    equivalents = load_equivalents()

    work = a.workdir.resolve() if a.workdir else Path(tempfile.mkdtemp(prefix="rockwalk-mutation-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        timeout = timeout_lines(a.timeout_multiplier, a.timeout_constant)
        if a.rerun_timeouts:
            if not (a.workdir and (work / "mutants").is_dir()):
                raise SystemExit("mutation.py: --rerun-timeouts needs the --workdir of an earlier run")
            cfg = [ln for ln in (work / "setup.cfg").read_text().splitlines() if not ln.startswith("timeout_")]
            (work / "setup.cfg").write_text("\n".join(cfg + timeout) + "\n")
            names = [k for k, v in results(work).items() if v == STATUS_TIMEOUT]
            print(f"re-running {len(names)} timed-out mutants", flush=True)
            r = mutmut(work, "run", "--max-children", str(a.max_children), *names) if names else None
        else:
            prepare(work, modules, tests, timeout)
            r = mutmut(work, "run", "--max-children", str(a.max_children))
        if r is not None and r.returncode != 0:
            print(r.stdout[-4000:], r.stderr[-4000:], sep="\n", file=sys.stderr)
            raise SystemExit(f"mutmut run failed (exit {r.returncode})")
        res = results(work)
        elapsed = time.perf_counter() - t0
        print(f"mutation testing: {', '.join(modules)} against {' '.join(tests)} "
              f"(mutmut, --max-children {a.max_children}, {elapsed:.0f} s)", flush=True)
        survivors = []
        for m in modules + (["all"] if len(modules) > 1 else []):
            prefix = dotted(m) + "." if m != "all" else ""
            mine = {k: v for k, v in res.items() if k.startswith(prefix)} if m != "all" else res
            c = {s: sum(1 for v in mine.values() if v == s) for s in (STATUS_KILLED, STATUS_SURVIVED, STATUS_TIMEOUT)}
            other = len(mine) - sum(c.values())
            score = (c[STATUS_KILLED] + c[STATUS_TIMEOUT]) / len(mine) if mine else float("nan")
            print(f"  {m:28s} mutants {len(mine):4d}  killed {c[STATUS_KILLED]:4d}  survived {c[STATUS_SURVIVED]:4d}  "
                  f"timed out {c[STATUS_TIMEOUT]:3d}  other {other:3d}  score {100 * score:5.1f} %")
            if m != "all":
                survivors += [k for k, v in mine.items() if v != STATUS_KILLED and v != STATUS_TIMEOUT]
                if other:
                    kinds = sorted({v for v in mine.values() if v not in c})
                    print(f"    other = {', '.join(kinds)}")
        explained, unexplained = [], []
        survivors.sort(key=lambda s: (function_of(s), int(s.rsplit("_", 1)[1])))
        diffs = diffs_of(work, survivors)
        for name in survivors:
            diff = diffs.get(name, "")
            lines, before = mutated_lines(diff), original_lines(diff)
            hit = next((e for e in equivalents if e["function"] == function_of(name)
                        and e["mutated"].strip() in lines and e["original"].strip() in before), None)
            (explained if hit else unexplained).append((name, res[name], lines, diff, hit))
        print(f"  equivalent survivors ({len(explained)}):")
        for name, status, lines, _, hit in explained:
            print(f"    {name} [{status}]: {lines[0] if lines else ''}\n      why: {hit['reason']}")
        print(f"  unexplained survivors ({len(unexplained)}):")
        for name, status, lines, diff, _ in unexplained:
            print(f"    {name} [{status}]: {lines[0] if lines else ''}")
            if a.diffs:
                print("      " + diff.strip().replace("\n", "\n      "))
        return 0
    finally:
        if a.keep or a.workdir:
            print(f"  scratch copy kept: {work} (cd there; python -m mutmut show NAME / browse)")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
