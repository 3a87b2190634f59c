"""benchmarks/mutation_equivalent.toml stays true to the code: every listed equivalent mutant names a function
that exists, an original line that is in it, a mutated line that differs from the original, and a reason.
benchmarks/mutation.py's own parsing helpers are checked on a real mutmut diff's shape."""
from __future__ import annotations

import ast
import importlib.util
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("mutation_bench", ROOT / "benchmarks" / "mutation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _functions(path: Path) -> dict[str, str]:
    """mutmut's names (module.x_func, module.xǁClassǁmethod) -> source of that function."""
    src = path.read_text()
    tree = ast.parse(src)
    mod = str(path.relative_to(ROOT))[:-3].replace("/", ".")
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out[f"{mod}.x_{node.name}"] = ast.get_source_segment(src, node)
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    out[f"{mod}.xǁ{node.name}ǁ{sub.name}"] = ast.get_source_segment(src, sub)
    return out


def test_equivalents_name_real_functions_and_real_mutations():
    data = tomllib.loads((ROOT / "benchmarks" / "mutation_equivalent.toml").read_text())
    entries = data["equivalent"]
    assert entries
    cache: dict[str, dict[str, str]] = {}
    for e in entries:
        assert set(e) == {"function", "original", "mutated", "reason"} and len(e["reason"]) > 20, e
        module = e["function"].split(".x")[0]
        path = ROOT / (module.replace(".", "/") + ".py")
        assert path.is_file(), e
        funcs = cache.setdefault(module, _functions(path))
        assert e["function"] in funcs, e
        lines = [ln.strip() for ln in funcs[e["function"]].splitlines()]
        assert e["original"] in lines, f"the original line is no longer in the function: {e}"
        assert e["mutated"] != e["original"], e


def test_bench_helpers():
    m = _bench()
    assert m.module_path("bridge.safety") == "bridge/safety.py" == m.module_path("bridge/safety.py")
    assert m.dotted("bridge/rtde/codec.py") == "bridge.rtde.codec"
    assert m.function_of("bridge.safety.xǁSafetyFilterǁfilter__mutmut_12") == "bridge.safety.xǁSafetyFilterǁfilter"
    diff = "--- a.py\n+++ b.py\n@@ -1 +1 @@\n-    x = 1\n+    x = 2\n"
    assert m.mutated_lines(diff) == ["x = 2"] and m.original_lines(diff) == ["x = 1"]
    for module, tests in m.TESTS.items():
        assert (ROOT / module).is_file() and all((ROOT / t).is_file() for t in tests)
