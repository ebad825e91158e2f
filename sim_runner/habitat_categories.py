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
names that need none.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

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


def normalise(name: str) -> str:
    """A label compared case- and space-insensitively ("Office_Chair" -> "office chair")."""
    return " ".join(name.replace("_", " ").lower().split())


def target_category(name: str | None, category_map: Mapping[str, str]) -> str | None:
    """Our category for a scene's object label (normalised), or None."""
    if not name:
        return None
    return category_map.get(normalise(name))


def read_category_table(path: str | Path) -> dict[str, str]:
    """Raw label (normalised) -> our category, from an HM3D or MP3D category table.

    Labels whose mpcat40 class is not one of ours are left out. Raises ValueError for a file in
    neither format.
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
        ours = MPCAT40_CATEGORIES.get(cells[cat_at])
        if ours is not None and cells[raw_at]:
            table[normalise(cells[raw_at])] = ours
    return table
