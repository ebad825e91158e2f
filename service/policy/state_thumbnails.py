"""The panorama thumbnails a session keeps for the live view, as arrays of its stored state.

``SessionState`` holds the JPEG thumbnails of its newest node's images (``thumbnails``) and
that node (``thumbnails_node``); ``to_bytes`` stores them as three arrays: the JPEGs joined,
their sizes, and the node. A state stored without them (before thumbnails were kept) reads as
having none. Pure: no web imports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from client.vocabulary import DIRECTIONS

_JPEG_START = b"\xff\xd8"


def thumbnail_arrays(thumbnails: Sequence[bytes], node: int) -> dict[str, np.ndarray]:
    """The arrays that store these thumbnails of this node."""
    return {
        "thumbnails": np.frombuffer(b"".join(thumbnails), np.uint8),
        "thumbnail_sizes": np.array([len(t) for t in thumbnails], np.int64),
        "thumbnails_node": np.array(node, np.int64),
    }


def thumbnails_from(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """``thumbnails`` and ``thumbnails_node`` from a stored state's arrays (none if it has
    none). Raises ValueError for arrays that are not what thumbnail_arrays writes."""
    if "thumbnails" not in arrays:
        return {"thumbnails": [], "thumbnails_node": -1}
    data, sizes = arrays["thumbnails"], arrays["thumbnail_sizes"]
    node = arrays["thumbnails_node"]
    if data.dtype != np.uint8 or data.ndim != 1 or sizes.dtype.kind not in "iu" or node.ndim:
        raise ValueError("the state's thumbnails are not stored as this server stores them")
    if sizes.ndim != 1 or len(sizes) > DIRECTIONS or (sizes < 0).any() or sizes.sum() != len(data):
        raise ValueError("the state's thumbnail sizes do not add up")
    blob, ends = data.tobytes(), np.cumsum(sizes).tolist()
    jpegs = [blob[end - size : end] for size, end in zip(sizes.tolist(), ends, strict=True)]
    if not all(j.startswith(_JPEG_START) for j in jpegs):
        raise ValueError("the state's thumbnails are not JPEG images")
    return {"thumbnails": jpegs, "thumbnails_node": int(node)}
