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
    assert second.index("torch==2.13.0") < second.index(".[dev,train,clients,warp]")


def test_ci_runs_exactly_the_readme_test_command():
    second = _bash_blocks()[1].strip()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert second in ci_lines


def _first_table(markdown: str) -> str:
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return "\n".join(lines[start:end])


def _commands_and_tables(page: Path) -> list[tuple[str, str]]:
    # --out may be followed by more options (report puts --scenarios after it).
    return re.findall(r"^(transport (?:compare|report) .*?--out (results/\S+)(?: .*)?)$", page.read_text(),
                      flags=re.M)


def _check_tables(page: Path) -> int:
    """Every `transport compare/report ... --out results/X` line on ``page`` is the command
    that wrote results/X (its "Regenerate with" line), and the table that file opens with
    (summary.md's per-policy table, report.md's overview) is on the page verbatim, as the
    first table after the command. Returns how many commands were checked."""
    text = page.read_text()
    commands = _commands_and_tables(page)
    for command, out in commands:
        folder = ROOT / out
        written = folder / ("report.md" if (folder / "report.md").exists() else "summary.md")
        source = written.read_text()
        assert f"```\n{command}\n```" in source, f"{written.relative_to(ROOT)} was written by another command"
        after_command = text[text.index(command):]
        assert _first_table(after_command) == _first_table(source), (
            f"{page.relative_to(ROOT)}: the table after the command for {out} differs from "
            f"{written.relative_to(ROOT)}")
    return len(commands)


def test_result_tables_in_docs_results_are_the_ones_the_commands_wrote():
    # The report overview, robust and mass-change; the report's per-suite tables are in
    # results/report/report.md, which the page links.
    assert _check_tables(ROOT / "docs" / "results.md") >= 3


def test_readme_headline_table_is_the_one_the_report_wrote():
    assert _check_tables(ROOT / "README.md") == 1
