"""The documentation holds: every relative link of README.md and docs/ resolves
(files and anchors), docs/configs.md documents exactly the keys the config schema
has, and the README's test command is the one CI runs."""

import importlib.util
import json
import re
import tomllib
from pathlib import Path

from jaxwalk import config, models, problem
from jaxwalk.studies import basin, search

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code (no links live there)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives a page's headings: lower case, inline code's backticks
    dropped, every character but letters, digits, ``-``, ``_`` and spaces removed,
    spaces made ``-``; a repeated heading gets ``-1``, ``-2``, ..."""
    seen, out = {}, set()
    for line in re.sub(r"^```.*?^```", "", text, flags=re.S | re.M).splitlines():
        m = re.match(r"#{1,6} (.*)", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).replace("`", "").strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def broken_links(page: Path, text: str) -> list[str]:
    """The relative links of ``text`` (the page at ``page``) that name no file of the
    repository, or an anchor that file lacks."""
    bad = []
    for target in LINK.findall(_prose(text)):
        if re.match(r"[a-z]+:", target):  # https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.is_relative_to(ROOT) or not file.exists():
            bad.append(f"{page.name}: {target} (no such file in the repository)")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file.read_text()):
            bad.append(f"{page.name}: {target} (no such heading)")
    return bad


def test_every_relative_link_of_the_readme_and_the_docs_resolves():
    bad = [b for page in PAGES for b in broken_links(page, page.read_text())]
    assert not bad, bad
    assert sum(len(LINK.findall(_prose(p.read_text()))) for p in PAGES) > 50  # the check saw the links


def test_the_link_check_finds_a_missing_file_a_missing_anchor_and_a_way_out():
    page = ROOT / "docs" / "guide.md"
    text = ("[a](configs.md#solver) [b](missing.md) [c](configs.md#no-such-key) [d](../../outside.md) "
            "![e](../experiments/basin/paper/survival.png) `[f](inline-code.md)` [g](https://example.org)")
    assert [b.split(": ", 1)[1] for b in broken_links(page, text)] == [
        "missing.md (no such file in the repository)", "configs.md#no-such-key (no such heading)",
        "../../outside.md (no such file in the repository)"]
    assert {"the-models-tables", "optimizeobjective", "basinslices"} <= anchors((ROOT / "docs" / "configs.md").read_text())


# tables keyed by a model's own names (parameters, quantities, coordinates), each
# documented by one row `<name>`
OPEN = {"laws", "optimize.tune", "optimize.require", "optimize.basin_scale", "basin.survival.scale", "search.grid",
        "search.sample.box"}


def _schema() -> dict[str, set[str]]:
    out = {"": set(config.TOP) | {"base"}, "start": set(config.START),
           "options": {o for n in models.NAMES for o in models.schema(n)["options"]},
           **{s: set(keys) for s, keys in config.SECTIONS.items()}}
    for module in (problem, basin, search):
        out.update({t: set(keys) for t, keys in module.TABLES.items()})
    return out


def _documented(text: str) -> dict[str, dict[str, str]]:
    """``{table: {key: its row}}`` of the page's hand-written tables: a heading
    ``## Top level`` or one naming `[table]` / `[[table]]` starts a table's rows."""
    text, rows, table = text.partition("<!-- begin:")[0], {}, None
    for line in text.splitlines():
        if line.startswith("#"):
            m = re.search(r"`\[\[?([\w.]+)\]?\]`", line)
            table = "" if line.strip() == "## Top level" else (m.group(1) if m else None)
        elif table is not None and line.startswith("| `"):
            rows.setdefault(table, {})[re.match(r"\| `([^`]+)`", line).group(1)] = line
    return rows


def _maker():
    spec = importlib.util.spec_from_file_location("make_configs", ROOT / "docs" / "make_configs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_configs_md_documents_every_schema_key_and_no_other():
    """The schema, as the code holds it: the top level, ``config.TOP`` and ``base``
    (read by ``config.read`` before the check); ``[solver]``, ``[simulate]``,
    ``[fixedpoint]``: ``config.SECTIONS`` (their defaults too); ``[start]``:
    ``config.START``; ``[options]``: every option of the zoo's models
    (``schema.json``); the command tables: ``problem.TABLES`` (``[optimize]``),
    ``studies.basin.TABLES`` and ``studies.search.TABLES``, the keys each ``spec()``
    passes to ``config.keys_of``; tables keyed by a model's own names: ``OPEN``.
    Each model's ``[params]`` and ``[initial]``: the next test."""
    text = (ROOT / "docs" / "configs.md").read_text()
    doc, schema = _documented(text), _schema()
    assert set(doc) == set(schema) | OPEN, sorted(set(doc) ^ (set(schema) | OPEN))
    for table, keys in schema.items():
        assert set(doc[table]) == keys, (table, sorted(set(doc[table]) ^ keys))
    for table in OPEN:
        assert all(k.startswith("<") for k in doc[table]), (table, doc[table])
    for section, spec in config.SECTIONS.items():  # and their defaults, as the code has them
        for key, (kind, default, _) in spec.items():
            cell = doc[section][key].split(" | ")[3].strip("` ")
            assert tomllib.loads(f"v = {cell}")["v"] == default, (section, key, cell)


def test_configs_md_holds_every_models_parameters_and_section_as_the_schema_has_them():
    """The block docs/make_configs.py writes is current (else: run it), and it holds
    each model's parameters, with their defaults, and its section coordinates."""
    maker, text = _maker(), (ROOT / "docs" / "configs.md").read_text()
    committed = json.loads((ROOT / "jaxwalk" / "models" / "schema.json").read_text())
    assert maker.page(text, committed) == text, "run: python docs/make_configs.py"
    block = text.partition(maker.BEGIN)[2].partition(maker.END)[0]
    for name in models.NAMES:
        part = block.partition(f"### `{name}`")[2].partition("### `")[0]
        rows = dict(re.findall(r"^\| `(\w+)` \| (.*) \|$", part, flags=re.M))
        s = committed[name]
        assert set(rows) == set(s["params"]) | set(s["section"]), name
        for k, spec in s["params"].items():
            assert rows[k].split(" | ")[1] == f"`{spec['default']!r}`", (name, k)


def test_the_readme_is_at_most_200_lines_and_its_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    commands = re.findall(r"^```bash\n(.*?)\n```", readme, flags=re.S | re.M)
    assert len(commands) >= 2 and "jaxwalk reproduce" in commands[0] and "pytest" in commands[1]
    assert commands[1] in (ROOT / ".ci" / "run").read_text().splitlines()
