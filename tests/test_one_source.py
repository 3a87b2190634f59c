"""One source per fact: the UR10's parameters are written once, in twin/model/ur10.py (UrParams, UR10, UR10E).

The code (twin/, bridge/, scripts/) must read them from there. This test scans every source file for a second
literal of them -- a DH length, a joint speed maximum (as written, e.g. 2.094 or 3.14, or folded from an
expression such as 2 * math.pi / 3), an effort limit -- and fails naming the file and line. The values looked for
come from twin.model.ur10 itself, so the test follows the source if a parameter changes.

Not looked for: the joint position limits (+-2 pi, +-pi) and a speed of exactly pi, which cannot be told apart
from angles written with math.pi. urdf/ur10.urdf keeps its numbers (it is data, with its sources); the URDF tests
hold it equal to the source (tests/urdf/test_urdf_ur10.py, tests/sim/test_arm.py). Tests may carry deliberate
independent copies (tests/model/test_ur10.py checks the source against docs/sources.md s5).
"""
from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import pytest

from twin.model.ur10 import UR10, UR10E

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("twin", "bridge", "scripts")
SOURCE = "twin/model/ur10.py"
#: files not scanned, each with the reason
EXCLUDED = {SOURCE: "the one source"}
#: a line carrying this marker is not scanned (a number that equals a UR10 parameter by coincidence)
MARKER = "not-a-ur10-parameter"
#: names an expression may use and still count as a constant (folded): angles in radians
PI_NAMES = {"pi": math.pi, "tau": math.tau, "TWO_PI": 2 * math.pi}


def _facts() -> dict[str, set[float]]:
    """The values a second literal would repeat, from the one source (magnitudes)."""
    dh = set()
    for p in (UR10, UR10E):
        dh |= {abs(v) for v in (p.d1, p.a2, p.a3, p.d4, p.d5, p.d6)}
    # speeds: as the source gives them (2 pi / 3) and as documents round them (2.094, 3.14, 3.1416, ...); a speed
    # of exactly pi is left out (it is every angle's pi)
    speed = set()
    for v in set(UR10.qd_max) | set(UR10E.qd_max):
        speed |= {round(v, k) for k in range(2, 7)}
        if v != math.pi:
            speed.add(v)
    effort = {float(v) for v in set(UR10.effort_max) | set(UR10E.effort_max)}
    return {"DH length": dh, "joint speed maximum": speed, "effort limit": effort}


FACTS = _facts()


def _match(value: float) -> str | None:
    v = abs(float(value))
    for what, values in FACTS.items():
        if any(abs(v - x) <= 1e-12 * max(1.0, x) for x in values):
            return what
    return None


def _fold(node: ast.AST) -> float | None:
    """The value of a constant expression of numbers and pi names (math.pi, np.pi, TWO_PI ...), else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in PI_NAMES:
        return PI_NAMES[node.id]
    if isinstance(node, ast.Attribute) and node.attr in PI_NAMES and isinstance(node.value, ast.Name):
        return PI_NAMES[node.attr]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _fold(node.operand)
        return None if v is None else (-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
        a, b = _fold(node.left), _fold(node.right)
        if a is None or b is None:
            return None
        if isinstance(node.op, ast.Div):
            return None if b == 0 else a / b
        return {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}[type(node.op)]
    return None


def literals_in_python(text: str) -> list[tuple[int, str, float]]:
    """(line, kind, value) of every number or constant expression in `text` that repeats a UR10 parameter.

    A whole constant expression is judged once (2 * math.pi / 3, not its 2 and 3); a bare pi name is an angle."""
    lines = text.splitlines()
    found, inside = [], set()
    for node in ast.walk(ast.parse(text)):
        if id(node) in inside or not isinstance(node, (ast.Constant, ast.BinOp, ast.UnaryOp)):
            continue
        v = _fold(node)
        if v is None:
            continue
        inside.update(id(n) for n in ast.walk(node))
        what = _match(v)
        if what and MARKER not in lines[node.lineno - 1]:
            found.append((node.lineno, what, v))
    return found


_NUMBER = re.compile(r"(?<![\w.])\d+\.\d+(?:[eE][-+]?\d+)?|(?<![\w.])\d+(?![\w.])")


def literals_in_text(text: str) -> list[tuple[int, str, float]]:
    """The same for a data or program file (TOML, URScript, Arduino): every number written in it."""
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        if MARKER in line:
            continue
        for m in _NUMBER.finditer(line):
            what = _match(float(m.group()))
            if what:
                found.append((n, what, float(m.group())))
    return found


def _scanned_files():
    for top in SCANNED:
        for path in sorted((ROOT / top).rglob("*")):
            rel = path.relative_to(ROOT).as_posix()
            if path.is_file() and "__pycache__" not in path.parts and rel not in EXCLUDED:
                if path.suffix in (".py", ".toml", ".script", ".ino"):
                    yield rel, path


def test_no_second_literal_of_the_ur10_parameters():
    offenders = []
    for rel, path in _scanned_files():
        text = path.read_text()
        hits = literals_in_python(text) if path.suffix == ".py" else literals_in_text(text)
        offenders += [f"{rel}:{line}: {value!r} looks like a UR10 {what}" for line, what, value in hits]
    assert offenders == [], "read it from twin.model.ur10 (UR10 / UR10E):\n" + "\n".join(offenders)


def test_the_scan_covers_the_code():
    names = {rel for rel, _ in _scanned_files()}
    assert {"twin/robot/streaming.py", "twin/robot/servo_model.py", "bridge/safety.py", "bridge/rtde/script.py",
            "bridge/rtde/rockwalk_servo.script", "twin/presets/scene_default.toml"} <= names
    assert SOURCE not in names


@pytest.mark.parametrize("snippet, what", [
    ("UR10_JOINT_SPEED_MAX = (2.094, 2.094, 3.14, 3.14, 3.14, 3.14)\n", "joint speed maximum"),
    ("caps = [2 * math.pi / 3] * 2\n", "joint speed maximum"),
    ("QD = (TWO_PI / 3,)\n", "joint speed maximum"),
    ("max_step = 3.1416 * period\n", "joint speed maximum"),
    ("UR10_DH = {'d': (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922)}\n", "DH length"),
    ("a = (0.0, -0.612, -0.5723)\n", "DH length"),
    ("effort = np.array([330.0, 330.0, 150.0, 56.0, 56.0, 56.0])\n", "effort limit"),
])
def test_the_scan_sees_a_planted_literal(snippet, what):
    hits = literals_in_python(snippet)
    assert hits and all(w == what for _, w, _ in hits)


def test_the_scan_leaves_angles_and_other_numbers_alone():
    code = ("import math\nq = (0.0, -math.pi / 2, math.pi, 2 * math.pi)\nperiod = 0.008\nn = 2.0\n"
            "gain = 300.0\nlag = 0.1 + 1 / 300\nstep = 2 * math.pi / 3 * 0  # zero\n"
            f"x = 56.0  # {MARKER}: a count\n")
    assert literals_in_python(code) == []
    assert literals_in_text("max_step = 0.025\nrate = 125\nspeed = 3.14\n") == [(3, "joint speed maximum", 3.14)]
