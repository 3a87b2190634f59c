"""The README's two commands, as .ci/run finds them: the block after each marker must be there (a lost marker
makes CI fail before it installs anything), install the project, and run the dry run and the test suite."""
from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _extract(marker: str) -> str:
    """The code block after `<!-- marker -->`, extracted by .ci/run's own awk program."""
    awk = next(line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("extract()"))
    out = subprocess.run(["bash", "-c", f"{awk}\nextract {marker}"], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip()


def test_the_main_command_installs_and_runs_a_dry_run():
    cmd = _extract("main-command")
    assert cmd.startswith("pip install -e . && ") and "rockwalk sim" in cmd, cmd


def test_the_test_command_installs_the_test_extra_and_runs_pytest():
    cmd = _extract("test-command")
    assert cmd.startswith('pip install -e ".[test]" && ') and "pytest" in cmd, cmd
