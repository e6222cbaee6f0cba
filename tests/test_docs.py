"""The README and the docs stay within their word limits, every relative link in them and
in CHANGELOG.md resolves (to a file, and to a heading where it names one), docs/env.md is
the page docs/gen_env_md.py writes from the TransportEnv docstring today, and the physics
sweep's table in docs/performance.md is the one its record prints."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", ROOT / "agents" / "models" / "README.md", *DOCS]
README_WORD_LIMIT = 2000
DOCS_PAGE_WORD_LIMIT = 2000
DOCS_TOTAL_WORD_LIMIT = 12000


def _words(path: Path) -> int:
    return len(path.read_text().split())  # as `wc -w` counts: runs of non-whitespace


def test_readme_has_at_most_2000_words():
    words = _words(ROOT / "README.md")
    assert words <= README_WORD_LIMIT, f"README.md has {words} words; move detail to docs/"


def test_docs_pages_stay_within_their_word_limits():
    """A reference, not a notebook: at most 2,000 words a page, 12,000 in docs/ in all."""
    counts = {page.name: _words(page) for page in DOCS}
    assert len(counts) >= 10
    too_long = {name: n for name, n in counts.items() if n > DOCS_PAGE_WORD_LIMIT}
    assert not too_long, f"docs pages over {DOCS_PAGE_WORD_LIMIT} words: {too_long}"
    total = sum(counts.values())
    assert total <= DOCS_TOTAL_WORD_LIMIT, f"docs/ has {total} words: {counts}"


def _without_code(markdown: str) -> str:
    text = re.sub(r"```.*?```", "", markdown, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def _relative_links(markdown: str) -> list[str]:
    # [text](target) and ![alt](target), without the code spans and blocks around them;
    # a bare "#anchor" is a link into the page itself
    targets = re.findall(r"\]\(([^)\s]+)\)", _without_code(markdown))
    return [t for t in targets if not re.match(r"^[a-z]+:", t)]


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text (a link's text, not its target) lowercased,
    every character but letters, digits, _, - and spaces dropped, spaces turned into -."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(markdown: str) -> set[str]:
    """The anchors of a page's headings; a repeated slug gets -1, -2, ... as on GitHub."""
    anchors, seen = set(), {}
    outside_code = re.sub(r"```.*?```", "", markdown, flags=re.S)
    for heading in re.findall(r"^#{1,6} +(.+?) *#*$", outside_code, flags=re.M):
        slug = _slug(heading)
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


def _broken_links(page: Path) -> list[str]:
    broken = []
    for target in _relative_links(page.read_text()):
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        if not linked.exists():
            broken.append(target)
        elif anchor and linked.suffix == ".md" and anchor not in _anchors(linked.read_text()):
            broken.append(f"{target} (no such heading)")
    return broken


def test_every_relative_link_in_readme_changelog_and_docs_resolves():
    checked = sum(len(_relative_links(page.read_text())) for page in PAGES)
    assert checked >= 10  # the pages do link to each other; a regex gone blind must fail
    broken = [f"{page.relative_to(ROOT)} -> {target}" for page in PAGES for target in _broken_links(page)]
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_link_check_sees_a_broken_link():
    assert _relative_links("see [x](missing.md) and [y](https://example.org) `[z](a.md)`") == ["missing.md"]


def test_link_check_sees_a_missing_heading(tmp_path):
    (tmp_path / "a.md").write_text("# Title\n\n## The vector env: `transport_env.vector`\n\n"
                                   "## Notes\n\n## Notes\n```\n# not a heading\n```\n")
    page = tmp_path / "b.md"
    page.write_text("[1](a.md#the-vector-env-transport_envvector) [2](a.md#notes-1) [3](a.md#title)\n"
                    "[4](a.md#not-a-heading) [5](a.md#notes-2) [6](#here) [7](c.md)\n\n## Here\n")
    assert _broken_links(page) == ["a.md#not-a-heading (no such heading)", "a.md#notes-2 (no such heading)",
                                   "c.md"]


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
