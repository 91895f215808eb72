"""Write the env's options table of docs/env.md from :class:`phev_marl.envs.EnvOptions` (the one list).

    python docs/tools/options_table.py          # rewrite the table between the markers
    python docs/tools/options_table.py --check  # exit 1 if docs/env.md is out of date (tests/test_options.py)
"""

from __future__ import annotations

import sys
from pathlib import Path

from phev_marl.envs.options import MULTI_ONLY_OPTIONS, PRESETS, option_docs

DOC = Path(__file__).resolve().parents[1] / "env.md"
START, END = "<!-- options:start -->", "<!-- options:end -->"


def _value(v: object) -> str:
    if isinstance(v, tuple):
        v = list(v)
    if isinstance(v, list):
        return "`[" + ", ".join(str(x) for x in v) + "]`"
    return f"`{v!r}`"


def table() -> str:
    """The markdown table: option, default, `paper` preset, unit, meaning."""
    paper = PRESETS["paper"]
    rows = ["| option | default | `paper` | unit | meaning |", "|---|---|---|---|---|"]
    for name, default, unit, doc in option_docs():
        multi = " (two-agent env only)" if name in MULTI_ONLY_OPTIONS else ""
        shown = _value(paper[name]) if name in paper else "="
        rows.append(f"| `{name}` | {_value(default)} | {shown} | {unit} | {doc}{multi} |")
    return "\n".join(rows)


def render(text: str) -> str:
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{table()}\n{END}{tail}"


def main(argv: list[str]) -> int:
    text = DOC.read_text()
    new = render(text)
    if "--check" in argv:
        if new != text:
            print(f"{DOC} is out of date: run python docs/tools/options_table.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
