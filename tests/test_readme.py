"""The README's two commands are the ones users and CI run."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bash_blocks():
    return re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)


def test_readme_starts_with_the_install_and_test_commands():
    first, second = _bash_blocks()[:2]
    assert first.strip().endswith("transport demo")
    assert "pip install torch==2.13.0" in second and second.strip().endswith("pytest")
    # torch's CPU build must come before the extra that depends on torch
    assert second.index("torch==2.13.0") < second.index(".[dev,train]")


def test_ci_runs_exactly_the_readme_test_command():
    second = _bash_blocks()[1].strip()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert second in ci_lines
