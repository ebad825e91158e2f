"""The frame size a YUV4MPEG2 (.y4m) file claims, read from its header without FFmpeg.

FFmpeg refuses a Y4M stream whose frames it cannot allocate with EBUSY ("Device or resource
busy"), which names neither the file's fault nor its size; the reader reports the claim instead.
"""

from __future__ import annotations

from pathlib import Path


def y4m_size(path: Path) -> tuple[int, int] | None:
    """(width, height) a YUV4MPEG2 file's header claims, or None for another file."""
    try:
        with open(path, "rb") as f:
            head = f.read(256).split(b"\n", 1)[0].split()
    except OSError:
        return None
    if not head or head[0] != b"YUV4MPEG2":
        return None
    size = {t[:1]: t[1:] for t in head[1:] if t[:1] in (b"W", b"H")}
    if set(size) != {b"W", b"H"} or not all(v.isdigit() and len(v) < 10 for v in size.values()):
        return None
    return int(size[b"W"]), int(size[b"H"])


def y4m_claim(path: Path) -> str | None:
    """What a Y4M file's header claims ("its Y4M header claims WxH frames"), or None."""
    size = y4m_size(path)
    return None if size is None else f"its Y4M header claims {size[0]}x{size[1]} frames"
