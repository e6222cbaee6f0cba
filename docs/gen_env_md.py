"""Write docs/env.md, the environment spec, from the ``TransportEnv`` docstring.

The docstring is the one copy of the spec (as Gymnasium's envs keep theirs);
``python docs/gen_env_md.py`` regenerates the page, and ``tests/test_docs.py`` fails
when the page is stale.
"""

from __future__ import annotations

import inspect
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "env.md"


def render() -> str:
    sys.path.insert(0, str(ROOT))
    from transport_env.env import TransportEnv

    doc = inspect.cleandoc(TransportEnv.__doc__)
    doc = re.sub(r"(?<!`)``([^`]+)``(?!`)", r"`\1`", doc)  # reST literals to markdown code
    summary, _, body = doc.partition("\n")
    name = TransportEnv.metadata["name"]
    return (f"# Environment spec: `{name}`\n\n"
            "<!-- Generated from the TransportEnv docstring (transport_env/env.py) by\n"
            "     `python docs/gen_env_md.py`. Edit the docstring, not this page. -->\n\n"
            f"{summary}\n{body}\n")


if __name__ == "__main__":
    PAGE.write_text(render())
    print(f"wrote {PAGE.relative_to(ROOT)}")
