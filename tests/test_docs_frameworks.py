"""Every Python snippet of docs/frameworks.md runs as written, against the real packages."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "frameworks.md"


def _snippets() -> list[tuple[str, str]]:
    """(section heading, code) of each ```python block, in page order."""
    found, heading = [], ""
    for part in re.split(r"(^## [^\n]*$|```python\n.*?\n```)", PAGE.read_text(), flags=re.M | re.S):
        if part.startswith("## "):
            heading = part[3:].strip()
        elif part.startswith("```python"):
            found.append((heading, part[len("```python\n"):-len("\n```")]))
    return found


SNIPPETS = _snippets()


def test_every_client_has_a_snippet():
    headings = [h for h, _ in SNIPPETS]
    assert headings == ["PettingZoo", "SuperSuit + stable-baselines3", "TorchRL", "BenchMARL"]


@pytest.mark.parametrize("heading, code", SNIPPETS, ids=[h for h, _ in SNIPPETS])
def test_snippet_runs(heading, code, tmp_path, monkeypatch):
    modules = re.findall(r"^(?:from|import) (\S+)", code, flags=re.M)
    # transport_env.wrappers.<framework> needs that framework.
    imported = {m.split(".")[0] for m in modules} | {
        m.split(".")[2] for m in modules if m.startswith("transport_env.wrappers.")}
    missing = sorted(m for m in imported if importlib.util.find_spec(m) is None)
    if missing:
        pytest.skip(f"{heading}: {', '.join(missing)} not installed (pip install -e '.[clients]')")
    # Run in this process (a fresh interpreter costs ~5 s of imports per snippet), in the
    # snippet's own namespace and a scratch folder.
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{PAGE.name}: {heading}", "exec"), {"__name__": "__main__"})
