"""The learning pipeline's file conventions.

- Every file it writes names its ``format`` and ``format_version``; :func:`check_format` refuses
  a file of another kind or version with a message that says which.
- Its option dataclasses (InverseConfig, LabelConfig, QConfig) round-trip through JSON: asdict
  with the tuple fields as lists, and back. The configs are frozen dataclasses whose tuple
  fields (betas, views...) JSON and torch's weights_only loader only keep as lists.
- A run's history (learning curve, loss per step) is a CSV of its rows' numbers:
  :func:`write_csv`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def config_to_dict(config: Any, tuple_fields: Iterable[str]) -> dict[str, Any]:
    """asdict(config) with each of tuple_fields as a list."""
    d = asdict(config)
    for name in tuple_fields:
        d[name] = list(d[name])
    return d


def config_from_dict(cls: type[T], d: Mapping[str, Any], tuple_fields: Iterable[str]) -> T:
    """cls(**d) with each of tuple_fields made a tuple again: config_to_dict's inverse."""
    d = dict(d)
    for name in tuple_fields:
        d[name] = tuple(d[name])
    return cls(**d)


def check_format(found: Any, where: str, what: str, fmt: str, version: int) -> None:
    """ValueError unless ``found`` (a file's top-level mapping) is of ``fmt`` at ``version``.

    where: the file or folder, for the message; what: the kind of file ("tours dataset").
    """
    if not isinstance(found, Mapping) or found.get("format") != fmt:
        raise ValueError(f"{where} is not a {what}: format is not {fmt!r}")
    if found.get("format_version") != version:
        raise ValueError(
            f"{where} has format_version {found.get('format_version')!r}; "
            f"this build reads {version}"
        )


def write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    """rows (dicts of the same keys, in order) as CSV at path, numbers to 6 significant
    digits; nothing is written when there are no rows."""
    if not rows:
        return
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(f"{r[k]:.6g}" for k in keys) for r in rows]
    path.write_text("\n".join(lines) + "\n")
