"""Textures of the embedded houses: floor patterns, and the contents world's furniture looks.

floor_texture gives one repeat of a room's floor pattern (FLOOR_PATTERNS) as a small image.
FurnitureTextures gives each pixel of a piece of furniture of the contents world the colour
of one of its parts (main, accent or trim) and a gain, from its kind's style (STYLES) and where
the pixel lies on the piece: on a face, the distance along it and the height; on a top, the
position across and away from the wall its back is against. Styles draw what the 2.5D grid
cannot hold: a table's or chair's legs with the shadow between them, doors and handles,
drawers, shelves of books, worktops, cushion seams, quilting, wood grain, basins. Everything is
vectorised over the pixels; nothing is random but hash01 of integer positions.
"""

from __future__ import annotations

import numpy as np

from sim_runner.embedded.looks import FLOOR_PATTERNS, RoomLook

TEXELS = 64  # floor textures are TEXELS x TEXELS over one period of the pattern
FALLBACK_RGB = (0.6, 0.6, 0.6)


def hash01(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer pair (texture noise)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663)
    h = (h ^ (h >> 13)) * 1274126177
    h ^= h >> 16
    return (h & 0xFFFF).astype(np.float32) / 65536.0


def floor_texture(look: RoomLook | None) -> tuple[np.ndarray, tuple[float, float]]:
    """(TEXELS, TEXELS, 3) texture, indexed [y texel, x texel], and its period (x, y) in
    metres: one repeat of the room's floor pattern (FLOOR_PATTERNS)."""
    n = TEXELS
    if look is None:
        return np.full((n, n, 3), FALLBACK_RGB, np.float32), (1.0, 1.0)
    pattern = FLOOR_PATTERNS[look.floor_pattern_id]
    s = look.floor_scale_m
    a, b = np.array(look.floor_rgb, np.float32), np.array(look.floor_rgb2, np.float32)
    frac = (np.arange(n) + 0.5) / n  # texel centres over one period
    gain = np.ones((n, n), np.float32)
    if pattern == "tiles":
        period = (s, s)
        grout = frac < 0.015 / s  # 1.5 cm joints
        mix = grout[:, None] | grout[None, :]
    elif pattern == "checker":
        period = (2 * s, 2 * s)
        half = (frac >= 0.5).astype(int)
        mix = (half[:, None] + half[None, :]) % 2 == 1
    elif pattern == "planks":
        # Four planks s wide across, each 6 s long, their end seams staggered.
        across, along = 4 * s, 12 * s
        plank = np.floor(frac * 4)  # which plank, for texel rows across the planks
        stagger = np.array([0.0, 0.5, 0.25, 0.75])[plank.astype(int)]
        pos = frac[None, :] * 2 + stagger[:, None]  # along, in plank lengths
        seam = ((frac * 4 - plank) < 0.08)[:, None] | ((pos - np.floor(pos)) < 0.02)
        gain = 0.85 + 0.3 * hash01(np.broadcast_to(plank[:, None], pos.shape), np.floor(pos))
        mix = seam
        if look.floor_axis == 0:  # planks along x: texture rows (y) run across them
            period = (along, across)
        else:
            mix, gain, period = mix.T, gain.T, (across, along)
    else:  # carpet: fine noise in 4 cm cells
        period = (1.28, 1.28)
        iy, ix = np.meshgrid(np.floor(frac * 32), np.floor(frac * 32), indexing="ij")
        gain = 0.88 + 0.2 * hash01(iy, ix)
        mix = np.zeros((n, n), bool)
    rgb = a + (b - a) * mix[..., None].astype(np.float32)
    return (rgb * gain[..., None]).astype(np.float32), period


# ---- furniture of the contents world ---------------------------------------------------------

#: The parameters of a style (metres unless said). Faces: leg_w, the width of the legs at a
#: face's ends, with the shadow beneath the piece between them below min(leg_top, top -
#: apron); pedestal, the height below which only the middle 40% stands (a toilet's foot);
#: plinth, a dark band at the foot; band, a band at the top in the colour of band_slot (0 main,
#: 1 accent, 2 trim); door_w, the width of doors or panels (seams between them; handle 1:
#: handles beside the seams); drawer_h, drawers' height (seams; handle 1: a handle on each);
#: shelf_h, shelves of books; vstripe, slats or glazing bars; split, a seam at this fraction
#: of the height (handle 2: a bar handle). Tops: top_slot, the slot a top shows (-1: its own);
#: seam_a, cushions' length across; stripe_b, quilting lines' period away from the wall;
#: grain 1: wood grain; inset, the border of an oval basin (inset_back: away from the back)
#: shown in inset_slot.
PARAMS = (
    "leg_w", "leg_top", "apron", "pedestal", "plinth", "band", "band_slot", "door_w", "drawer_h",
    "shelf_h", "vstripe", "split", "handle", "top_slot", "seam_a", "stripe_b", "grain", "inset",
    "inset_back", "inset_slot",
)  # fmt: skip
_P = {name: k for k, name in enumerate(PARAMS)}
_DEFAULTS = {"leg_top": 99.0, "band_slot": -1.0, "top_slot": -1.0, "inset_slot": 2.0}

_SEATED = {"leg_w": 0.05, "leg_top": 0.1}  # short feet under upholstery
_TABLE = {"leg_w": 0.06, "apron": 0.07, "grain": 1}
_STEM = {"leg_w": 0.001}  # a thin dark stand beneath a lamp shade or a screen
_CASE = {"plinth": 0.08, "band": 0.04, "band_slot": 1}  # a cabinet's plinth and top edge
_WORKTOP = {**_CASE, "plinth": 0.1, "top_slot": 1}

#: Each kind's styles of its (main, accent, trim) parts; {} is plain.
STYLES: dict[str, tuple[dict[str, float], dict[str, float], dict[str, float]]] = {
    "bed": ({"leg_w": 0.06, "leg_top": 0.12, "stripe_b": 0.22}, {"door_w": 0.35}, {}),
    "couch": ({**_SEATED, "seam_a": 0.6}, {**_SEATED, "door_w": 0.6}, {}),
    "chair": (
        {"leg_w": 0.05, "apron": 0.05},
        {"leg_w": 0.05, "leg_top": 0.42, "vstripe": 0.09},
        {},
    ),
    "dining_table": (_TABLE, {}, {}),
    "coffee_table": ({**_TABLE, "leg_w": 0.05, "apron": 0.05}, {}, {}),
    "desk": (_TABLE, {}, {**_STEM, "leg_top": 0.8}),
    "toilet": ({"pedestal": 0.3, "inset": 0.05, "inset_back": 0.2}, {"band": 0.03}, {}),
    "sink": ({"pedestal": 0.7, "inset": 0.07, "inset_back": 0.05}, {}, {}),
    "bathtub": ({"plinth": 0.05, "band": 0.04, "band_slot": 2}, {}, {}),
    "shower": ({"vstripe": 0.45, "band": 0.05, "band_slot": 2, "plinth": 0.1}, {}, {}),
    "tv_stand": ({"door_w": 0.4, "plinth": 0.05}, {}, {**_STEM, "leg_top": 0.6}),
    "nightstand": (
        {"drawer_h": 0.2, "handle": 1, "plinth": 0.05},
        {},
        {**_STEM, "leg_top": 0.75},
    ),
    "dresser": ({**_CASE, "drawer_h": 0.22, "handle": 1, "band": 0.03}, {}, {}),
    "wardrobe": ({**_CASE, "door_w": 0.5, "handle": 1, "band": 0.05}, {}, {}),
    "bookshelf": ({"shelf_h": 0.35}, {}, {}),
    "counter": ({**_WORKTOP, "door_w": 0.5, "handle": 1}, {}, {}),
    "island": ({**_WORKTOP, "door_w": 0.6}, {}, {}),
    "fridge": ({"split": 0.62, "handle": 2}, {}, {}),
    "sideboard": (
        {**_CASE, "door_w": 0.4, "handle": 1, "leg_w": 0.05, "leg_top": 0.15, "plinth": 0.0},
        {},
        {},
    ),
    "cabinet": ({**_CASE, "door_w": 0.45, "handle": 1, "band": 0.0, "plinth": 0.06}, {}, {}),
}
_SHADOW = 0.8  # the gain of the floor seen in the shade beneath a piece
_SEAM_M = 0.012  # half the width of a seam between doors, drawers or cushions


def _style_matrix() -> tuple[np.ndarray, dict[str, int]]:
    """(the (styles + 1, PARAMS) float32 matrix, its first row per kind); the last row is plain."""
    rows, first = [], {}
    for kind, styles in STYLES.items():
        first[kind] = len(rows)
        for style in styles:
            row = [float(style.get(name, _DEFAULTS.get(name, 0.0))) for name in PARAMS]
            rows.append(row)
    rows.append([_DEFAULTS.get(name, 0.0) for name in PARAMS])
    return np.array(rows, np.float32), first


_MATRIX, _FIRST = _style_matrix()
_COLUMNS = np.ascontiguousarray(_MATRIX.T)  # (PARAMS, styles): a parameter's values, by style
_SET = np.not_equal(_MATRIX, _MATRIX[-1])  # (styles, PARAMS): where a style leaves the plain one


class FurnitureTextures:
    """The contents world's furniture looks of one house: each object's styles and frame.

    objects: the house's (HouseObject: id, kind, bbox_xy, facing); an id past the last is the
    renderer's fallback and stays plain. A top's coordinates are (a, b): a across the piece
    along the wall its back is against, b away from it (free-standing: a along its long side).
    """

    def __init__(self, objects: list) -> None:
        n = len(objects)
        self.style = np.full((n + 1, 3), len(_MATRIX) - 1, np.intp)
        # Faces, per (object, 1 if the face is across x): where s starts along it, its length.
        self.face = np.zeros((2, 2 * (n + 1)), np.float32)
        self.face[1] = 1.0
        # Tops, per object: a = ax x + ay y + a0, b = bx x + by y + b0, then La, Lb.
        self.top = np.zeros((8, n + 1), np.float32)
        self.top[:, n] = (1, 0, 0, 0, 1, 0, 1, 1)
        for o in objects:
            if o.kind in _FIRST:
                self.style[o.id] = _FIRST[o.kind] + np.arange(3)
            x0, y0, x1, y1 = o.bbox_xy
            self.face[:, 2 * o.id] = (x0, x1 - x0)
            self.face[:, 2 * o.id + 1] = (y0, y1 - y0)
            side = o.facing or ("S" if x1 - x0 >= y1 - y0 else "W")
            self.top[:, o.id] = {
                "S": (1, 0, -x0, 0, 1, -y0, x1 - x0, y1 - y0),
                "N": (1, 0, -x0, 0, -1, y1, x1 - x0, y1 - y0),
                "W": (0, 1, -y0, 1, 0, -x0, y1 - y0, x1 - x0),
                "E": (0, 1, -y0, -1, 0, x1, y1 - y0, x1 - x0),
            }[side]

    def shade(
        self,
        obj: np.ndarray,
        slot: np.ndarray,
        top: np.ndarray,
        hx: np.ndarray,
        hy: np.ndarray,
        x_face: np.ndarray,
        z: np.ndarray,
        h: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slot, gain, beneath) of furniture pixels: which of its object's colours (0 main,
        1 accent, 2 trim) each shows and how bright, and whether it sees the floor in the
        shade beneath the piece instead (between legs; its gain then applies to the floor).
        Per pixel (N,): obj its object id, slot its part's, top whether it sees a top (else a
        face: x_face, across x), hx, hy the world point it sees (m), z that point's height,
        h the top of the part (m)."""
        style = self.style[obj, slot]
        out = slot.astype(np.float32)
        gain = np.ones(len(obj), np.float32)
        beneath = np.zeros(len(obj), bool)
        f = np.flatnonzero(~top)
        if len(f):
            key = 2 * obj[f] + x_face[f]
            s = np.where(x_face[f], hy[f], hx[f]) - np.take(self.face[0], key)
            length = np.take(self.face[1], key)
            p, on = np.take(_COLUMNS, style[f], axis=1), _used(style[f])
            out[f], gain[f], beneath[f] = _face(p, on, out[f], s, length, z[f], h[f], obj[f])
        t = np.flatnonzero(top)
        if len(t):
            g = np.take(self.top, obj[t], axis=1)
            a = g[0] * hx[t] + g[1] * hy[t] + g[2]
            b = g[3] * hx[t] + g[4] * hy[t] + g[5]
            p, on = np.take(_COLUMNS, style[t], axis=1), _used(style[t])
            out[t], gain[t] = _top(p, on, out[t], a, b, g[6], g[7], obj[t])
        return out.astype(np.intp), gain, beneath


def _used(style: np.ndarray) -> dict[str, bool]:
    """Which parameters any of the styles (row indices) sets away from its default."""
    present = np.bincount(style, minlength=len(_MATRIX)) > 0
    return dict(zip(PARAMS, _SET[present].any(axis=0).tolist()))


def _divisions(pos: np.ndarray, length: np.ndarray, size: np.ndarray):
    """Panels of about size along [0, length): (the panel count, the position in panels, the
    distance to the nearest division line, whether that line is inside)."""
    n = np.maximum(np.rint(length / np.where(size > 0, size, np.inf)), 1.0)
    q = pos * n / np.maximum(length, 1e-3)
    k = np.rint(q)
    return n, q, np.abs(q - k) * length / n, (size > 0) & (k > 0) & (k < n)


def _face(p, on, slot, s, length, z, h, obj) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(slot, gain, beneath) of face pixels from their styles p, (PARAMS, N); on: the
    parameters some of these pixels' styles use (the others are skipped)."""
    col = {name: p[k] for name, k in _P.items()}
    gain = np.ones(len(s), np.float32)
    if on["door_w"]:  # doors or panels, handles beside the seams between them
        _, _, off, inner = _divisions(s, length, col["door_w"])
        gain *= np.where(inner & (off < _SEAM_M), 0.55, 1.0)
        knob = (col["handle"] == 1) & inner & (off > 0.025) & (off < 0.05)
        slot = np.where(knob & (np.abs(z - 0.55 * h) < 0.1), 2.0, slot)
    if on["drawer_h"]:  # drawers between the plinth and the top band, a handle on each
        body = np.maximum(h - col["plinth"] - col["band"], 1e-3)
        m, q, off, inner = _divisions(z - col["plinth"], body, col["drawer_h"])
        gain *= np.where(inner & (off < _SEAM_M), 0.55, 1.0)
        pull = (col["drawer_h"] > 0) & (col["handle"] == 1) & (np.abs(s - 0.5 * length) < 0.07)
        slot = np.where(pull & (np.abs(q - np.floor(q) - 0.5) * body / m < 0.018), 2.0, slot)
    if on["split"]:  # a split door (a fridge's), with a bar handle
        zs = col["split"] * h
        gain *= np.where((col["split"] > 0) & (np.abs(z - zs) < _SEAM_M), 0.5, 1.0)
        bar = (col["handle"] == 2) & (s > 0.04) & (s < 0.07)
        slot = np.where(bar & (np.abs(np.abs(z - zs) - 0.2) < 0.15), 2.0, slot)
    if on["vstripe"]:  # slats or glazing bars
        period = np.where(col["vstripe"] > 0, col["vstripe"], np.inf)
        bars = (col["vstripe"] > 0) & (s / period - np.floor(s / period) < 0.15)
        gain *= np.where(bars, 0.65, 1.0)
    if on["shelf_h"]:
        slot, gain = _books(col, slot, gain, s, length, z, h, obj)
    # Legs at the ends with the shadow beneath the piece between them; a toilet's foot.
    under = np.zeros(len(s), bool)
    if on["leg_w"]:
        leg = col["leg_w"]
        low = z < np.minimum(col["leg_top"], h - col["apron"])
        under = (leg > 0) & low & (s > leg) & (s < length - leg)
    if on["pedestal"]:
        under |= (z < col["pedestal"]) & (np.abs(s - 0.5 * length) > 0.2 * length)
    gain = np.where(under, _SHADOW, gain)
    if on["plinth"]:
        gain *= np.where(z < col["plinth"], 0.55, 1.0)
    if on["band"]:
        band = (col["band"] > 0) & (z > h - col["band"]) & (col["band_slot"] >= 0)
        slot = np.where(band, col["band_slot"], slot)
    return slot, gain, under


def _books(col, slot, gain, s, length, z, h, obj) -> tuple[np.ndarray, np.ndarray]:
    """Shelves of books: boards in the piece's colour, books of its accent and trim colours."""
    shelves = col["shelf_h"] > 0
    size = np.where(shelves, col["shelf_h"], 1.0)
    shelf = np.floor(z / size)
    fz = z - shelf * size
    board = (fz < 0.03) | (z > h - 0.04) | (s < 0.03) | (s > length - 0.03)
    book = np.floor(s / 0.045).astype(np.int64)
    key = shelf.astype(np.int64) + 131 * obj.astype(np.int64)
    r, r2 = hash01(book, key), hash01(book + 7, 3 * key + 1)
    upright = fz < (0.55 + 0.4 * r2) * size
    books = shelves & ~board
    colour = np.where(r < 0.45, 1.0, np.where(r < 0.9, 2.0, 0.0))
    slot = np.where(books & upright, colour, slot)
    gain = np.where(books, np.where(upright, 0.7 + 0.4 * r2, 0.3), gain)
    return slot, gain


def _top(p, on, slot, a, b, len_a, len_b, obj) -> tuple[np.ndarray, np.ndarray]:
    """(slot, gain) of top pixels from their styles p, (PARAMS, N); on as for _face."""
    col = {name: p[k] for name, k in _P.items()}
    gain = np.ones(len(a), np.float32)
    if on["top_slot"]:
        slot = np.where(col["top_slot"] >= 0, col["top_slot"], slot)
    if on["seam_a"]:  # cushions
        _, _, off, inner = _divisions(a, len_a, col["seam_a"])
        gain *= np.where(inner & (off < 0.015), 0.6, 1.0)
    if on["stripe_b"]:  # quilting
        period = np.where(col["stripe_b"] > 0, col["stripe_b"], np.inf)
        lines = (col["stripe_b"] > 0) & (b / period - np.floor(b / period) < 0.1)
        gain *= np.where(lines, 0.8, 1.0)
    if on["grain"]:  # boards 15 cm wide, streaks 2 cm
        streak = hash01(np.floor(b / 0.02).astype(np.int64), obj.astype(np.int64))
        joint = b - np.floor(b / 0.15) * 0.15 < 0.006
        gain *= np.where(col["grain"] > 0, np.where(joint, 0.75, 0.9 + 0.16 * streak), 1.0)
    if on["inset"]:  # an oval basin
        inset, back = col["inset"], col["inset_back"]
        ra = np.maximum(len_a / 2 - inset, 1e-3)
        rb = np.maximum((len_b - back) / 2 - inset, 1e-3)
        da, db = (a - len_a / 2) / ra, (b - back - (len_b - back) / 2) / rb
        basin = (inset > 0) & (da * da + db * db < 1.0)
        slot = np.where(basin, col["inset_slot"], slot)
        gain *= np.where(basin, 0.85, 1.0)
    return slot, gain
