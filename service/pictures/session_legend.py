"""The session picture's colours, and its header: the title and the legend of what is drawn.

Colours are BGR (cv2's order). Each legend key is drawn by ``legend_glyph`` as a small sample
of how the map draws it.
"""

from __future__ import annotations

import cv2
import numpy as np

from service.pictures.canvas import (
    FONT,
    LEGEND_SCALE,
    PAD,
    TEXT_BGR,
    TITLE_SCALE,
    PictureView,
    fit_text,
    put_text,
)

# Drawing colours, BGR.
EDGE_BGR = (95, 95, 95)
NODE_BGR = (0, 0, 0)
OPEN_BGR = (215, 130, 30)  # blue: direction still in the heap
BEST_BGR = (140, 40, 0)  # deep blue: the best open direction of all nodes
CLOSED_BGR = (160, 160, 160)  # grey: direction already popped
POPPED_BGR = (0, 100, 255)  # orange: the last pop
AGENT_BGR = (170, 20, 200)  # purple: the hollow agent circle and its heading
GOAL_BGR = (30, 160, 30)  # green: the last short-term goals
TRAIL_BGR = (215, 175, 225)  # faint purple: where the agent has been
HEADER_BGR = (245, 245, 245)


# Legend: (key, label); each key is drawn by legend_glyph.
_LEGEND = (
    ("node", "node"),
    ("open", "open dir"),
    ("best", "best open"),
    ("popped", "last pop"),
    ("closed", "popped"),
    ("agent", "agent"),
    ("goal", "goals"),
    ("trail", "trail"),
)
_GLYPH_W = 24
_ITEM_GAP = 12
_LINE_H = 18
_TITLE_H = 22


def legend_rows(width: int) -> list[list[tuple[str, str, int]]]:
    """Legend items wrapped to the picture's width: rows of (key, label, x)."""
    rows: list[list[tuple[str, str, int]]] = [[]]
    x = PAD
    for key, label in _LEGEND:
        w = _GLYPH_W + 4 + cv2.getTextSize(label, FONT, LEGEND_SCALE, 1)[0][0]
        if rows[-1] and x + w > width - PAD:
            rows.append([])
            x = PAD
        rows[-1].append((key, label, x))
        x += w + _ITEM_GAP
    return rows


def header_height(width: int) -> int:
    return _TITLE_H + _LINE_H * len(legend_rows(width)) + 4


def legend_glyph(img: np.ndarray, key: str, x: int, cy: int) -> None:
    aa = cv2.LINE_AA
    mid = (x + _GLYPH_W // 2, cy)
    if key == "node":
        cv2.circle(img, mid, 5, NODE_BGR, -1, aa)
    elif key in ("open", "best", "popped", "closed"):
        color = {"open": OPEN_BGR, "best": BEST_BGR, "popped": POPPED_BGR, "closed": CLOSED_BGR}
        thick = {"open": 2, "best": 3, "popped": 3, "closed": 1}[key]
        r = {"open": 4, "best": 5, "popped": 5, "closed": 2}[key]
        cv2.line(img, (x + 2, cy), (x + _GLYPH_W - 6, cy), color[key], thick, aa)
        cv2.circle(img, (x + _GLYPH_W - 6, cy), r, color[key], -1, aa)
    elif key == "agent":
        cv2.circle(img, (x + 8, cy), 6, AGENT_BGR, 2, aa)
        cv2.arrowedLine(img, (x + 14, cy), (x + _GLYPH_W, cy), AGENT_BGR, 2, aa, tipLength=0.5)
    elif key == "goal":
        for k in range(3):
            cv2.circle(img, (x + 5 + 7 * k, cy), 3, GOAL_BGR, -1, aa)
    elif key == "trail":
        cv2.line(img, (x + 2, cy + 3), (x + _GLYPH_W - 2, cy - 3), TRAIL_BGR, 2, aa)


def draw_header(img: np.ndarray, title: str, view: PictureView) -> None:
    img[: view.header_px] = HEADER_BGR
    cv2.line(img, (0, view.header_px - 1), (view.width_px, view.header_px - 1), (200, 200, 200))
    put_text(
        img, fit_text(title, TITLE_SCALE, view.width_px - 2 * PAD), (PAD, 16), TITLE_SCALE, TEXT_BGR
    )
    for r, row in enumerate(legend_rows(view.width_px)):
        cy = _TITLE_H + r * _LINE_H + _LINE_H // 2 - 2
        for key, label, x in row:
            legend_glyph(img, key, x, cy)
            cv2.putText(
                img,
                label,
                (x + _GLYPH_W + 4, cy + 4),
                FONT,
                LEGEND_SCALE,
                TEXT_BGR,
                1,
                cv2.LINE_AA,
            )
