"""Every `docs/models/<name>.md#<anchor>` cited in the code exists, and nothing cites the model
sheets that live outside the repository (`seed1-equations.md`, `seed2-model.md`).

An anchor exists when a heading of the file produces it under the slug rule mkdocs uses
(Python-Markdown's `toc` extension): the heading text folded to ASCII, punctuation dropped,
lower-cased, runs of spaces and hyphens turned into one `-`.
"""

import pathlib
import re
import unicodedata

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "models"
CODE_DIRS = ("jarc", "tuning", "tests", "examples", "benchmarks")
CITATION = re.compile(r"docs/models/([A-Za-z0-9_.-]+\.md)(?:#([A-Za-z0-9_-]+))?")
OLD_SHEETS = ("seed1-equations.md", "seed2-model.md")
#: "sheet 2.8", "Sheet section 5", "sheet s.7": a section of the old sheets, cited by number.
OLD_SECTION = re.compile(r"\bsheet\s+(?:section\s+|s\.)?\d", re.IGNORECASE)


def slugify(text: str, separator: str = "-") -> str:
    """`markdown.extensions.toc.slugify`, the default of mkdocs and mkdocs-material."""
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", separator, text)


def anchors(path: pathlib.Path) -> set[str]:
    """The anchors of the Markdown headings of `path` outside fenced code blocks (a repeated
    heading gets `_1`, `_2`, ... as in Python-Markdown)."""
    found, fenced = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            fenced = not fenced
            continue
        match = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if fenced or not match:
            continue
        slug, n = slugify(match.group(1)), 1
        unique = slug
        while unique in found:
            unique, n = f"{slug}_{n}", n + 1
        found.add(unique)
    return found


def code_files():
    """The Python files of `CODE_DIRS`, this test excepted (it names the old sheets)."""
    for name in CODE_DIRS:
        yield from (
            p for p in sorted((ROOT / name).rglob("*.py")) if p != pathlib.Path(__file__).resolve()
        )


def citations():
    """`(file, line number, markdown file, anchor or None)` for every citation in the code."""
    out = []
    for path in code_files():
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for match in CITATION.finditer(line):
                out.append((path.relative_to(ROOT), number, match.group(1), match.group(2)))
    return out


def test_slug_rule():
    assert slugify("7. Sensors and driver") == "7-sensors-and-driver"
    assert slugify("2.4 Valve command and the sign of g") == "24-valve-command-and-the-sign-of-g"
    assert slugify("0.4 The L2 column of Table I") == "04-the-l2-column-of-table-i"
    assert slugify("Quarter car (seed 1)") == "quarter-car-seed-1"


def test_the_code_cites_the_model_docs():
    cited = {md for _, _, md, _ in citations()}
    assert {"quarter_car.md", "cylinder.md"} <= cited


@pytest.mark.parametrize("name", ["quarter_car.md", "cylinder.md"])
def test_model_docs_exist_with_numbered_sections(name):
    found = anchors(DOCS / name)
    assert any(a.startswith("1-") for a in found) and any(a.startswith("2-") for a in found)


def test_every_cited_anchor_exists():
    missing = []
    cache = {}
    for source, number, md, anchor in citations():
        path = DOCS / md
        if not path.is_file():
            missing.append(f"{source}:{number}: docs/models/{md} does not exist")
            continue
        if anchor is None:
            continue
        if md not in cache:
            cache[md] = anchors(path)
        if anchor not in cache[md]:
            missing.append(f"{source}:{number}: no heading of docs/models/{md} gives #{anchor}")
    assert not missing, "\n".join(missing)


def test_every_anchor_linked_inside_the_docs_exists():
    missing = []
    for path in sorted(DOCS.glob("*.md")):
        found = anchors(path)
        text = path.read_text(encoding="utf-8")
        for anchor in re.findall(r"\]\(#([A-Za-z0-9_-]+)\)", text):
            if anchor not in found:
                missing.append(f"{path.name}: #{anchor}")
    assert not missing, "\n".join(missing)


def test_no_code_cites_the_old_sheets():
    offenders = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in code_files()
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if any(sheet in line for sheet in OLD_SHEETS) or OLD_SECTION.search(line)
    ]
    assert not offenders, "cite docs/models/*.md instead: " + ", ".join(offenders)
