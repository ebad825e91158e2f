"""The detection files a hostile tester sent: each case's text and what its refusal says
(shared by the reader's tests and the ingest's)."""

from __future__ import annotations

import json

GOOD = {"image_id": 0, "category_id": 65, "bbox": [0, 0, 10, 10], "score": 0.9}
BIG = "9" * 5000  # past Python's 4300-digit limit for int("...")
H = W = 40

#: (file text, what the refusal says): each a case a hostile tester sent.
HOSTILE = {
    "deep nesting": ("[" * 100000 + "]" * 100000, "nested too deeply"),
    "images is a number": (json.dumps({"images": 5, "annotations": [GOOD]}), "'images' is 5"),
    "image id a list": (
        json.dumps({"images": [{"id": [1], "file_name": "1.png"}], "annotations": [GOOD]}),
        "each listed image needs an id",
    ),
    "detection's image id a list": (
        json.dumps([{**GOOD, "image_id": [0]}]),
        "detection 0 has image_id [0]",
    ),
    "5000-digit image id": (
        json.dumps([GOOD])[:-1] + ', {"image_id": ' + BIG + ', "category_id": 65}]',
        "a number of more than 4300 digits",
    ),
    "5000-digit frame number": (
        json.dumps({"images": [{"id": 0, "file_name": BIG + ".png"}], "annotations": [GOOD]}),
        "image_id 0, which names no frame",
    ),
    "category id true": (json.dumps([{**GOOD, "category_id": True}]), "category_id True"),
    "score NaN": (json.dumps([GOOD])[:-2] + ', "score": NaN}]', "NaN is not a number"),
    "box past float": (json.dumps([{**GOOD, "bbox": [0, 0, 10, 10**400]}]), "has bbox"),
    "box of strings": (json.dumps([{**GOOD, "bbox": ["0", "0", "1", "1"]}]), "has bbox"),
    "box beyond any frame": (json.dumps([{**GOOD, "bbox": [1e300, 1e300, 1e300, 1]}]), "has bbox"),
    "huge category ids": (
        json.dumps({"categories": [{"id": 1e300, "name": "bed"}], "annotations": [GOOD]}),
        "'categories' must list",
    ),
    "polygon of strings": (
        json.dumps([{**GOOD, "segmentation": [["0", "0", "1", "1", "5", "5"]]}]),
        "a polygon coordinate",
    ),
    "polygon nested": (
        json.dumps([{**GOOD, "segmentation": [[[0, 0], [1, 1], [5, 5]]]}]),
        "a polygon that is not",
    ),
    "RLE with negative counts": (
        json.dumps([{**GOOD, "segmentation": {"size": [H, W], "counts": [-5, 10]}}]),
        "RLE counts",
    ),
    "not UTF-8": ("\udcff", "cannot be read"),
}
