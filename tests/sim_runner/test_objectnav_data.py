"""The gzipped ObjectNav episode files of tests/data/objectnav are what their plain source,
tests/data/objectnav/make_objectnav.py, writes (compared decoded, as JSON)."""

from __future__ import annotations

import gzip
import importlib.util
import json
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data" / "objectnav"


def generator():
    spec = importlib.util.spec_from_file_location("make_objectnav", DATA / "make_objectnav.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_episode_file_has_its_source_in_the_generator() -> None:
    committed = {p.relative_to(DATA).as_posix() for p in DATA.rglob("*.json.gz")}
    assert committed == set(generator().FILES)


def test_the_committed_files_equal_what_the_generator_writes(tmp_path: Path) -> None:
    gen = generator()
    for path in gen.write(tmp_path):
        rel = path.relative_to(tmp_path)
        made = json.loads(gzip.decompress(path.read_bytes()))
        committed = json.loads(gzip.decompress((DATA / rel).read_bytes()))
        assert committed == made, f"{rel} differs: run python {DATA / 'make_objectnav.py'}"
