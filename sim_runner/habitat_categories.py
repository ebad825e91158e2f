"""Which of a scan's object labels are our categories: the scene datasets' own category tables.

A semantic scene names its objects with raw labels: HM3D's are free text ("office chair",
"armchair", "bed frame", "toilet seat"), MP3D's raw names sit under mpcat40 classes. Exact names
miss most of them, and plain "table" (MP3D's mpcat40 table covers desks, coffee and side tables)
is not a dining table. habitat-sim ships each dataset's table from raw label to mpcat40:

- ``data/hm3d_semantics/hm3dsem_category_mappings.tsv``: tab-separated, header
  ``raw_category  category  mpcat40``;
- ``data/matterport_semantics/matterport_category_mappings.tsv``: columns separated by four
  spaces, ``index raw_category category ... mpcat40index mpcat40``.

:func:`read_category_table` reads either into raw label -> our category, through
:data:`MPCAT40_CATEGORIES`. Without a table, :data:`DEFAULT_CATEGORY_MAP` maps the few exact
names that need none. A model of other classes (HM3D ObjectNav's chair, bed, plant, toilet,
tv_monitor, sofa, which are mpcat40 names) gets them through the same tables: an mpcat40 class
that is one of its classes is itself (:func:`read_category_table` with ``categories``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from client.vocabulary import CATEGORIES

#: mpcat40 classes -> ours. mpcat40 has no dining table ("table" is every table), so the
#: dining table episodes of these datasets cannot be told from desks: left out.
MPCAT40_CATEGORIES: dict[str, str] = {
    "bed": "bed",
    "chair": "chair",
    "sofa": "couch",
    "toilet": "toilet",
}

#: Labels that are our categories as they stand (Gibson's COCO-style names, mpcat40's), for
#: scenes read without a category table.
DEFAULT_CATEGORY_MAP: dict[str, str] = {
    "bed": "bed",
    "chair": "chair",
    "couch": "couch",
    "sofa": "couch",
    "dining table": "dining_table",
    "toilet": "toilet",
}


def default_category_map(categories: Sequence[str] = CATEGORIES) -> dict[str, str]:
    """Labels that name one of categories as they stand, for scenes read without a table: each
    class's own name, and DEFAULT_CATEGORY_MAP's that name one of them (the five: exactly it)."""
    own = {normalise(c): c for c in categories}
    return {**own, **{k: v for k, v in DEFAULT_CATEGORY_MAP.items() if v in categories}}


def normalise(name: str) -> str:
    """A label compared case- and space-insensitively ("Office_Chair" -> "office chair")."""
    return " ".join(name.replace("_", " ").lower().split())


def target_category(name: str | None, category_map: Mapping[str, str]) -> str | None:
    """Our category for a scene's object label (normalised), or None."""
    if not name:
        return None
    return category_map.get(normalise(name))


def read_category_table(path: str | Path, categories: Sequence[str] = CATEGORIES) -> dict[str, str]:
    """Raw label (normalised) -> one of categories, from an HM3D or MP3D category table: the
    label's mpcat40 class where that is one of them, else its MPCAT40_CATEGORIES name.

    Labels whose mpcat40 class is none of categories are left out. Raises ValueError for a file
    in neither format.
    """
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    if not lines:
        raise ValueError(f"{path} is empty")
    header = lines[0]
    if "\t" in header:
        split = "\t"
    elif "    " in header:
        split = "    "
    else:
        raise ValueError(f"{path}: neither tab- nor four-space-separated")
    columns = [c.strip() for c in header.split(split)]
    if "raw_category" not in columns or "mpcat40" not in columns:
        raise ValueError(f"{path}: no raw_category and mpcat40 columns in {columns}")
    raw_at, cat_at = columns.index("raw_category"), columns.index("mpcat40")
    table: dict[str, str] = {}
    for line in lines[1:]:
        cells = [c.strip() for c in line.split(split)]
        if len(cells) <= max(raw_at, cat_at):
            continue
        mpcat40 = cells[cat_at]
        ours = mpcat40 if mpcat40 in categories else MPCAT40_CATEGORIES.get(mpcat40)
        if ours in categories and cells[raw_at]:
            table[normalise(cells[raw_at])] = ours
    return table
