"""No room over its size (issue 22, item 4): no module of the package over 700 lines, no class
over 500, a class counted with the project's own classes it inherits (a mixin split off is
still the same room)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "bullet_therapy"
MODULE_LINES = 700
CLASS_LINES = 500

FILES = sorted(PKG.rglob("*.py"))


def _classes():
    """name -> (lines of its own body, the names of its bases, where), over the whole package."""
    found = {}
    for f in FILES:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = [b.id if isinstance(b, ast.Name) else getattr(b, "attr", None) for b in node.bases]
                found.setdefault(node.name, []).append(
                    (node.end_lineno - node.lineno + 1, [b for b in bases if b], f"{f.relative_to(PKG)}:{node.lineno}"))
    return found


CLASSES = _classes()


def _inherited_lines(name, seen=()):
    """Lines of the class ``name`` plus those of the project's classes it inherits (each once)."""
    total, seen = 0, set(seen) | {name}
    for lines, bases, _ in CLASSES.get(name, ())[:1]:
        total += lines
        for b in bases:
            if b in CLASSES and b not in seen:
                extra, more = _inherited_lines(b, seen)
                total += extra
                seen |= more
    return total, seen


def test_the_counts_are_read():
    assert "TrialLoop" in CLASSES and _inherited_lines("TrialLoop")[0] > 50


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_over_700_lines(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MODULE_LINES, f"{path.relative_to(PKG)} has {n} lines (at most {MODULE_LINES})"


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_no_class_over_500_lines_with_its_mixins(name):
    n, family = _inherited_lines(name)
    where = CLASSES[name][0][2]
    assert n <= CLASS_LINES, f"{name} ({where}) has {n} lines with {sorted(family - {name})} (at most {CLASS_LINES})"
