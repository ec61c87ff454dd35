"""Every relative link in README.md and docs/**/*.md reaches a file, and its #anchor a heading.

The README was split into docs/ pages (issue 22); a page moved or a heading renamed later would
otherwise leave links that GitHub shows as 404s or that land at the top of a page. External
links (http, https, mailto) are not followed: the suite runs offline.
"""
import re
from pathlib import Path
from urllib.parse import unquote

ROOT = Path(__file__).resolve().parent.parent

FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
INLINE_CODE = re.compile(r"`+[^`]*`+")
# [text](target) and ![alt](target), with an optional "title"; the text may hold code spans.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = ("http://", "https://", "mailto:")


def pages(root=ROOT):
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def _prose_lines(text):
    """The lines outside fenced code blocks (a link or '#' inside a fence is code, not Markdown)."""
    fenced = False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            yield line


def slug(heading):
    """GitHub's anchor for a heading: lowercase, punctuation dropped except '-' and '_',
    spaces to '-'."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path):
    """Every anchor a page offers, with GitHub's -1, -2, ... for repeated headings."""
    seen = {}
    out = set()
    for line in _prose_lines(path.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        out.add(base if n == 0 else f"{base}-{n}")
        seen[base] = n + 1
    return out


def links(path):
    for lineno, line in enumerate(_prose_lines(path.read_text(encoding="utf-8")), 1):
        # Code spans are stripped so that `[--out DIR](...)`-like text in code is not a link;
        # the link text itself may be a code span, which leaves "[](target)".
        for m in LINK.finditer(INLINE_CODE.sub("", line)):
            yield m.group(1)


def broken_links(files, root=ROOT):
    """One line per link that does not resolve: 'page: target: why'."""
    problems = []
    for page in files:
        for target in links(page):
            if target.startswith(EXTERNAL):
                continue
            file_part, _, anchor = target.partition("#")
            dest = (page.parent / unquote(file_part)).resolve() if file_part else page
            name = page.relative_to(root)
            if not dest.exists():
                problems.append(f"{name}: {target}: no such file")
                continue
            if anchor and dest.suffix == ".md" and anchor.lower() not in anchors(dest):
                problems.append(f"{name}: {target}: no heading '#{anchor}' in {dest.name}")
    return problems


def test_every_relative_link_resolves():
    files = pages()
    assert (ROOT / "docs" / "index.md") in files
    assert broken_links(files) == []


def test_index_lists_every_page():
    index = ROOT / "docs" / "index.md"
    listed = {(index.parent / t.partition("#")[0]).resolve() for t in links(index)}
    missing = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "docs").rglob("*.md"))
               if p != index and p.resolve() not in listed]
    assert missing == []


def test_a_broken_link_is_found(tmp_path):
    (tmp_path / "docs" / "sub").mkdir(parents=True)
    (tmp_path / "docs" / "img").mkdir()
    (tmp_path / "docs" / "img" / "a.png").write_bytes(b"")
    (tmp_path / "docs" / "target.md").write_text(
        "# The map's score, and its range (3-D)\n\n```\n# not a heading\n```\n## Twice\n## Twice\n")
    (tmp_path / "docs" / "sub" / "page.md").write_text(
        "[ok](../target.md#the-maps-score-and-its-range-3-d) ![img](../img/a.png)\n"
        "[twice](../target.md#twice-1) [web](https://example.org/x#y) `[code](nowhere.md)`\n"
        "[gone](../missing.md) ![gone](img/a.png) [bad anchor](../target.md#not-a-heading)\n"
        "[fenced heading](../target.md#twice-2)\n"
        "```\n[in a fence](nowhere.md)\n```\n")
    got = broken_links([tmp_path / "docs" / "sub" / "page.md"], root=tmp_path)
    assert got == [
        "docs/sub/page.md: ../missing.md: no such file",
        "docs/sub/page.md: img/a.png: no such file",
        "docs/sub/page.md: ../target.md#not-a-heading: no heading '#not-a-heading' in target.md",
        "docs/sub/page.md: ../target.md#twice-2: no heading '#twice-2' in target.md",
    ]


def test_slug_matches_github():
    # Worked by hand from the anchors GitHub gives these headings.
    assert slug("The study and its analysis (paper Sec. III-D, III-E)") == \
        "the-study-and-its-analysis-paper-sec-iii-d-iii-e"
    assert slug("Speed: start-up, the session loop, analysis") == "speed-start-up-the-session-loop-analysis"
    assert slug("`export` and `import-bids`") == "export-and-import-bids"
    assert slug("snake_case stays") == "snake_case-stays"


#: A path the pages name in code, e.g. `bullet_therapy/sim/world.py`, `tests/core/test_shoulder.py`.
CODE_PATH = re.compile(r"`((?:bullet_therapy|tests|bench|tools|assets|docs)/[\w./-]+)`")


def stale_code_paths(files, root=ROOT):
    """One line per file or folder a page names in a code span that is not in the checkout:
    after code moves (issue 22) a page pointing at the old place misleads a newcomer."""
    problems = []
    for page in files:
        for line in _prose_lines(page.read_text(encoding="utf-8")):
            for m in CODE_PATH.finditer(line):
                path = m.group(1).rstrip("/.")
                if "*" in path or "<" in path:
                    continue
                if not (root / path).exists():
                    problems.append(f"{page.relative_to(root)}: {path}")
    return problems


def test_every_code_path_named_exists():
    assert stale_code_paths(pages()) == []


def test_a_stale_code_path_is_found(tmp_path):
    (tmp_path / "bullet_therapy" / "sim").mkdir(parents=True)
    (tmp_path / "bullet_therapy" / "sim" / "world.py").write_text("")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("`bullet_therapy/sim/world.py` and `bullet_therapy/world.py`, "
                                           "`bullet_therapy/sim/`\n```\n`bullet_therapy/gone.py`\n```\n")
    assert stale_code_paths([tmp_path / "docs" / "a.md"], root=tmp_path) == ["docs/a.md: bullet_therapy/world.py"]
