"""File labels (BIDS-like: ``sub-<id>_task-<label>_run-<k>``): pure string work."""

from __future__ import annotations

import unicodedata

__all__ = ["sanitize_label"]


def sanitize_label(label, key: str = "label") -> str:
    """A BIDS label: ASCII letters and digits only, case kept.

    Accents are folded first (``"Zoë"`` -> ``"Zoe"``), then every other character (spaces,
    ``-``, ``_``, punctuation, other scripts) is dropped: ``"sub 01-b"`` -> ``"sub01b"``.
    A label left empty raises ValueError.
    """
    folded = unicodedata.normalize("NFKD", str(label)).encode("ascii", "ignore").decode("ascii")
    clean = "".join(c for c in folded if c.isascii() and c.isalnum())
    if not clean:
        raise ValueError(f"{key}: {label!r} has no ASCII letter or digit to make a file label")
    return clean
