"""Rewrite the models' tables of docs/configs.md (every zoo model's ``[params]`` and
``[initial]``) from ``jaxwalk/models/schema.json``, which ``python -m
jaxwalk.models`` derives from the models:

    python docs/make_configs.py

``tests/test_docs.py`` checks that the committed page is what this writes.
"""

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "configs.md"
SCHEMA = ROOT / "jaxwalk" / "models" / "schema.json"
BEGIN = "<!-- begin: the models' tables, written by docs/make_configs.py from jaxwalk/models/schema.json -->"
END = "<!-- end: the models' tables -->"


def _range(s: dict) -> str:
    lo = "-inf" if s["lo"] is None else repr(s["lo"])
    hi = "inf" if s["hi"] is None else repr(s["hi"])
    return f"{'(' if s['open_lo'] else '['}{lo}, {hi}]"


def tables(schema: dict) -> str:
    """The block between ``BEGIN`` and ``END``: per model, its parameters (float,
    range, default, meaning) and its section coordinates (default: its guess)."""
    out = []
    for name, m in schema.items():
        out += [f"### `{name}`", "", f"`[params]` (`jaxwalk params {name}`; all floats):", "",
                "| key | range | default | meaning |", "|---|---|---|---|"]
        out += [f"| `{k}` | {_range(s)} | `{s['default']!r}` | {s['doc']}"
                + ("" if s.get("tunable", True) else " (not tunable by `[optimize]`)") + " |"
                for k, s in m["params"].items()]
        out += ["", f"`[initial]`: the section, `{len(m['section'])}` floats, each an angle in (-pi, pi] rad or "
                "a rate within +-100 rad/s; default the model's guess:", "",
                "| key | kind | default |", "|---|---|---|"]
        out += [f"| `{c}` | {'angle [rad]' if c in m['angles'] else 'rate [rad/s]'} | `{m['guess'][c]!r}` |"
                for c in m["section"]]
        options = m["options"]
        out += ["", "`[options]`: " + ("; ".join(
            f"`{o}` one of {', '.join(f'`{json.dumps(v)}`' for v in c)} (default `{json.dumps(c[0])}`)"
            for o, c in options.items()) or "none") + ".", ""]
        for key, modes in m.get("tables", {"": m["domains"]}).items():
            out += [f"Modes (`[start].domain`{', `[laws]` keys' if m.get('laws') else ''})"
                    + (f" with `{key}`" if key else "") + ": " + ", ".join(f"`{d}`" for d, _ in modes) + ".", ""]
        for contacts, laws in m.get("laws", {}).items():
            out += [f"`[laws]` under `contacts = \"{contacts}\"` (per mode: a list of law names; default, then "
                    "the laws it can take):", "", "| mode | default | allowed |", "|---|---|---|"]
            out += [f"| mode `{mode}` | {', '.join(f'`{n}`' for n in v['default'])} | "
                    f"{', '.join(f'`{n}`' for n in v['allowed'])} |" for mode, v in laws.items()]
            out += [""]
    return "\n".join(out)


def page(text: str, schema: dict) -> str:
    """``text`` (the page) with its block of models' tables rewritten."""
    head, _, rest = text.partition(BEGIN + "\n")
    _, _, tail = rest.partition(END)
    return f"{head}{BEGIN}\n{tables(schema)}{END}{tail}"


if __name__ == "__main__":
    PAGE.write_text(page(PAGE.read_text(), json.loads(SCHEMA.read_text())))
    print(PAGE)
