"""The README stays short, every relative link in it and in docs/ resolves, docs/env.md
is the page docs/gen_env_md.py writes from the TransportEnv docstring today, and the
physics sweep's table in docs/performance.md is the one its record prints."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "agents" / "models" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_WORD_LIMIT = 2000


def test_readme_has_at_most_2000_words():
    words = len((ROOT / "README.md").read_text().split())
    assert words <= README_WORD_LIMIT, f"README.md has {words} words; move detail to docs/"


def _relative_links(markdown: str) -> list[str]:
    # [text](target) and ![alt](target), without the code spans and blocks around them
    text = re.sub(r"```.*?```", "", markdown, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    return [t for t in targets if not re.match(r"^[a-z]+:", t) and not t.startswith("#")]


def test_every_relative_link_in_readme_and_docs_resolves():
    broken = []
    checked = 0
    for page in PAGES:
        for target in _relative_links(page.read_text()):
            checked += 1
            if not (page.parent / target.split("#")[0]).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert checked >= 10  # the pages do link to each other; a regex gone blind must fail
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_link_check_sees_a_broken_link():
    assert _relative_links("see [x](missing.md) and [y](https://example.org) `[z](a.md)`") == ["missing.md"]


def test_docs_env_md_is_generated_from_the_current_docstring():
    spec = importlib.util.spec_from_file_location("gen_env_md", ROOT / "docs" / "gen_env_md.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert (ROOT / "docs" / "env.md").read_text() == gen.render(), (
        "docs/env.md is stale: run  python docs/gen_env_md.py")


def test_readme_layout_of_the_code_is_a_tree_of_at_most_15_lines():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Layout of the code"):]
    tree = re.search(r"```\n(.*?)\n```", section, flags=re.S).group(1).splitlines()
    folders = {line.split()[0] for line in tree if line and not line[0].isspace()}
    assert len(tree) <= 15
    assert {"transport_env/", "baselines/", "agents/", "tests/", "docs/"} <= folders


def test_readme_usage_example_has_10_lines_and_runs(capsys):
    example = re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)[0]
    assert len(example.splitlines()) <= 10
    exec(compile(example, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == example.count("print(") and all(printed)


def test_the_core_imports_neither_the_benchmark_nor_baselines_nor_agents():
    """The README's "Layout of the code": importing the env core (every module but the CLI)
    loads nothing of transport_env.benchmark, baselines or agents. A fresh interpreter,
    since this one has imported them all."""
    core = sorted(p.stem for p in (ROOT / "transport_env").glob("*.py") if p.stem not in ("__init__", "cli"))
    assert {"env", "vector", "config", "policy", "warp_backend"} <= set(core)
    if importlib.util.find_spec("mujoco_warp") is None:  # the warp extra (not in RLlib's venv)
        core.remove("warp_backend")
    code = ("import sys\n"
            f"for name in {core!r}: __import__('transport_env.' + name)\n"
            "import transport_env.wrappers\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('baselines', 'agents')\n"
            "             or m.startswith('transport_env.benchmark')))")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                          check=True)
    assert done.stdout.strip() == "[]"
    # and the check sees an import when there is one
    done = subprocess.run([sys.executable, "-c", code.replace("import sys\n", "import sys, baselines\n")],
                          env=env, capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "['baselines']"


def test_docs_physics_sweep_table_is_the_record_s():
    spec = importlib.util.spec_from_file_location("physics_sweep", ROOT / "scripts" / "physics_sweep.py")
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    table = sweep.table(sweep._record(str(ROOT / "docs" / "physics_sweep.json")))
    assert table.count("\n") >= len(sweep.SETTINGS) + 1  # a header, a rule and a row per setting
    assert table in (ROOT / "docs" / "performance.md").read_text(), (
        "docs/performance.md's sweep table is stale: paste  python scripts/physics_sweep.py --table")
