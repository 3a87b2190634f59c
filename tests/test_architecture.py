"""The architecture's import rules (docs/ARCHITECTURE.md), checked on the source and in a fresh interpreter.

- model/, estimation/ and robot/ load no pybullet; model/ and estimation/ import nothing from sim/;
- each twin subpackage imports only the parts it may (below; twin.config, the TOML loader, and twin.errors, the
  typed errors, are shared by all);
- nothing in twin imports bridge or scripts; bridge/ and scripts/ use no private name of twin.
Imports inside functions count too (the AST is walked, not just the module's top).
"""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TWIN = ROOT / "twin"

#: what each part of twin may import from twin (besides itself, twin.config and twin.errors)
ALLOWED = {
    "model": set(),
    "robot": {"model"},
    "estimation": {"model", "robot"},
    "control": {"model", "estimation", "robot"},
    "analysis": set(),
    "runs": {"model", "analysis"},
    "sim": {"model", "robot"},
    # experiments replay and shadow the controller's runs: they take its configuration and timing from control
    "experiments": {"model", "sim", "robot", "estimation", "analysis", "runs", "control"},
}
#: parts that must not load pybullet, even indirectly
NO_PYBULLET = ("model", "estimation", "robot", "control", "analysis", "runs")


def _modules(pkg: Path):
    return sorted(p for p in pkg.rglob("*.py"))


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path):
    """(imported module, [names]) for every import statement in the file, absolute form."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, [], a.asname) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names], None))
    return out


def _twin_part(module: str, names: list[str]) -> list[str]:
    """The twin parts an import reaches: twin.sim.scene -> ['sim']; from twin import model -> ['model']."""
    if module == "twin":
        return names
    if module.startswith("twin."):
        return [module.split(".")[1]]
    return []


def test_every_twin_module_belongs_to_a_known_part():
    top_level = {"__init__", "config", "errors", "plotting"}
    for path in TWIN.glob("*.py"):
        assert path.stem in top_level, f"{path.name}: put it in one of the parts {sorted(ALLOWED)}"
    for d in TWIN.iterdir():
        if d.is_dir() and (d / "__init__.py").exists():
            assert d.name in ALLOWED, f"twin/{d.name}: a new part needs its rule in this test and in the docs"


@pytest.mark.parametrize("part", sorted(ALLOWED))
def test_each_part_imports_only_what_it_may(part):
    allowed = ALLOWED[part] | {part, "config", "errors"}
    offenders = []
    for path in _modules(TWIN / part):
        for module, names, _ in _imports(path):
            for p in _twin_part(module, names):
                if p not in allowed:
                    offenders.append(f"{path.relative_to(ROOT)}: {module} {names or ''}")
            if module.split(".")[0] in ("bridge", "scripts"):
                offenders.append(f"{path.relative_to(ROOT)}: {module}")
            if part in NO_PYBULLET and module.split(".")[0] == "pybullet":
                offenders.append(f"{path.relative_to(ROOT)}: pybullet")
    assert offenders == []


def test_twin_never_imports_bridge_or_scripts():
    offenders = []
    for path in _modules(TWIN):
        for module, _, _ in _imports(path):
            if module.split(".")[0] in ("bridge", "scripts"):
                offenders.append(f"{path.relative_to(ROOT)}: {module}")
    assert offenders == []


def test_pure_parts_do_not_load_pybullet_in_a_fresh_interpreter():
    mods = [_module_name(p) for part in NO_PYBULLET for p in _modules(TWIN / part)]
    mods += ["twin.sim.imu", "twin.sim.model_imu", "twin.sim.object_urdf", "twin.sim.dissipation", "twin.config", "twin.errors"]
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods)
            + "bad = [m for m in ('pybullet', 'bridge', 'scripts') if m in sys.modules]\nprint(','.join(bad))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"pure twin modules loaded: {r.stdout.strip()}"


def test_bridge_and_scripts_use_no_private_name_of_twin():
    offenders = []
    for top in ("bridge", "scripts"):
        for path in _modules(ROOT / top):
            tree = ast.parse(path.read_text())
            aliases = set()
            for module, names, asname in _imports(path):
                if module == "twin" or module.startswith("twin."):
                    offenders += [f"{path.relative_to(ROOT)}: {module}.{n}" for n in names if n.startswith("_")]
                    if asname:
                        aliases.add(asname)
                    aliases.update(n for n in names if not n[:1].isupper())  # modules imported by name
            for node in ast.walk(tree):
                if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                        and node.attr.startswith("_") and not node.attr.startswith("__")):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert offenders == []


def test_the_checker_sees_a_violation(tmp_path):
    """The rules above can fail: a planted import of sim/ from model/ is reported."""
    f = tmp_path / "bad.py"
    f.write_text("def f():\n    from twin.sim.scene import Scene\n    import pybullet\n")
    parts = [p for module, names, _ in _imports(f) for p in _twin_part(module, names)]
    assert parts == ["sim"]
    assert "pybullet" in [m for m, _, _ in _imports(f)]


def test_no_file_cites_a_path_outside_the_repository():
    """Citations point into the repository (docs/sources.md), never at a file a clone does not have."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    bad = []
    for f in files:
        path = ROOT / f
        if path.suffix in (".png", ".gif", ".mp4") or not path.is_file():
            continue
        text = path.read_text(errors="replace")
        for needle in ("REFERENCE" + ".md", "REFERENCE" + " s", "../" + "shared", "/" + "work/"):
            if needle in text:
                bad.append(f"{f}: {needle}")
    assert bad == []
