"""A vectorised column raycaster over a House's 2.5D grid: RGB, z-depth, semantic, instance.

Each image column casts one horizontal ray through the grid: an exact grid walk (the ray's
crossings of grid lines, merged by sorting). Every cell it passes is a box from the floor to
the cell's height; the floor itself is a box of height 0. Seen from the camera, a box hides
every pixel whose elevation slope (rise over horizontal run) is at most its occluding slope:
the slope to its near top edge when it is taller than the camera (its front face shows), to
its far top edge when lower (its top shows as well). So a pixel sees the first cell along the
ray whose occluding slope reaches the pixel's slope. Along a ray the running maximum of those
slopes is monotone, and a pixel's slope is linear in its row, so the rows each cell takes are
counted directly: no per-pixel search. Pixels that no cell reaches see the ceiling at
WALL_HEIGHT_M.

A pixel (u, v) looks along (f, u + 0.5 - W/2, H/2 - v - 0.5) in camera coordinates (forward,
right, up): its slope is (H/2 - v - 0.5) / hypot(f, u + 0.5 - W/2). Depth is z-depth: the
horizontal distance times f / hypot(f, u + 0.5 - W/2). Colours come from the house's looks
only: the same house and pose always give the same pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_runner.embedded.house import (
    SURFACE_ACCENT,
    SURFACE_FRAME,
    SURFACE_MAIN,
    SURFACE_TRIM,
    SURFACE_WALL,
    WALL_HEIGHT_M,
    House,
)
from sim_runner.embedded.looks import CONTENTS_WORLDS
from sim_runner.embedded.textures import FALLBACK_RGB, TEXELS, FurnitureTextures, floor_texture
from sim_runner.nav_env import Observation, SimCamera

DEFAULT_MAX_RANGE_M = 12.0
# Ray lengths tried before max_range_m, metres: most views close within the first.
_STAGES_M = (4.0, 8.0)
_SLOPE_CLIP = 1.0e4
_TEXELS = TEXELS
_NO_HIT_RGB = (0.05, 0.05, 0.05)
_FALLBACK_RGB = FALLBACK_RGB
#: render_surfaces' id of a pixel that sees the ceiling or nothing.
SURFACE_NONE = 255


@dataclass
class _Tables:
    """A house's grids, flattened, and one palette of every colour a pixel can take.

    palette rows: wall colour per room (+1 fallback), main, accent and trim colour per object
    (+1 fallback triple), the door frame, the ceiling, no return, then each room's floor texture
    (+1 fallback), _TEXELS^2 texels each. Floor textures repeat every (period_x, period_y) m.
    textures: the furniture's looks in the contents world (None in the classic world).
    """

    version: int
    grid_w: int
    grid_h: int
    height: np.ndarray
    surface: np.ndarray
    room: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    n_rooms: int
    n_objects: int
    palette: np.ndarray  # (P, 3) float32
    base_object: int
    base_frame: int
    base_ceiling: int
    base_none: int
    base_floor: int
    period_x: np.ndarray  # (R + 1,) metres
    period_y: np.ndarray  # (R + 1,) metres
    textures: FurnitureTextures | None = None


def _tables(house: House) -> _Tables:
    """The house's tables, built on first use and whenever the house changes."""
    cache = house.render_cache
    if isinstance(cache, _Tables) and cache.version == house.version:
        return cache
    n_rooms, n_objects = len(house.rooms), len(house.objects)
    walls = [r.look.wall_rgb for r in house.rooms] + [_FALLBACK_RGB]
    objects = np.empty((n_objects + 1, 3, 3), np.float32)
    objects[-1] = _FALLBACK_RGB
    for o in house.objects:
        objects[o.id] = (o.rgb, o.accent_rgb, o.accent_rgb if o.trim_rgb is None else o.trim_rgb)
    textures, periods = [], []
    for look in [r.look for r in house.rooms] + [None]:
        texture, period = floor_texture(look)
        textures.append(texture.reshape(-1, 3))
        periods.append(period)
    fixed = [house.frame_rgb, house.ceiling_rgb, _NO_HIT_RGB]
    palette = np.concatenate(
        [
            np.array(walls, np.float32),
            objects.reshape(-1, 3),
            np.array(fixed, np.float32),
            np.concatenate(textures).astype(np.float32),
        ]
    )
    base_object = n_rooms + 1
    base_frame = base_object + 3 * (n_objects + 1)
    h, w = house.shape
    tables = _Tables(
        version=house.version,
        grid_w=w,
        grid_h=h,
        height=np.ascontiguousarray(house.height, np.float32).ravel(),
        surface=house.surface.ravel(),
        room=house.room.ravel(),
        semantic=house.semantic.ravel(),
        instance=house.instance.ravel(),
        n_rooms=n_rooms,
        n_objects=n_objects,
        palette=palette,
        base_object=base_object,
        base_frame=base_frame,
        base_ceiling=base_frame + 1,
        base_none=base_frame + 2,
        base_floor=base_frame + 3,
        period_x=np.array([p[0] for p in periods], np.float32),
        period_y=np.array([p[1] for p in periods], np.float32),
        textures=FurnitureTextures(house.objects) if house.world in CONTENTS_WORLDS else None,
    )
    house.render_cache = tables
    return tables


@dataclass
class _Rays:
    """One ray per image column, walked through the grid (see _walk_staged).

    dx, dy: (cols,) direction; cos_col: (cols,) z-depth factor f / hypot(f, du). t_in: (cols, L)
    entry distances in cells; t_in_m, t_out_m: entry and exit distances in metres; col: grid
    column, cell: flat cell index, top: the cell's top height (m), each (cols, L).
    """

    dx: np.ndarray
    dy: np.ndarray
    cos_col: np.ndarray
    t_in: np.ndarray
    t_in_m: np.ndarray
    t_out_m: np.ndarray
    col: np.ndarray
    cell: np.ndarray
    top: np.ndarray


@dataclass
class _Pixels:
    """What each pixel's ray stops at, every array (cols, rows bottom-up).

    seg: flat index into the rays' (cols, L) segments of the cell it meets (a harmless one for
    a miss); first: its column's first segment; hit: whether a cell stops it; pix_slope: its
    elevation slope; h_hit: the met cell's top (m); tin: distance (m) where the ray enters that
    cell; on_top: it meets the top of a low box rather than a face; ceiling: it sees the
    ceiling instead; dist: horizontal distance (m) to what it sees, 0 for nothing.
    """

    seg: np.ndarray
    first: np.ndarray
    hit: np.ndarray
    pix_slope: np.ndarray
    h_hit: np.ndarray
    tin: np.ndarray
    on_top: np.ndarray
    ceiling: np.ndarray
    dist: np.ndarray


def render(
    house: House,
    x: float,
    y: float,
    heading_rad: float,
    camera: SimCamera | None = None,
    max_range_m: float = DEFAULT_MAX_RANGE_M,
) -> Observation:
    """The camera's view from world (x, y) metres, heading radians CCW from +x.

    Pinhole camera (camera.width x camera.height, HFOV camera.hfov_deg, square pixels) at
    camera.height_m above the floor, zero pitch. Nothing beyond max_range_m (metres,
    horizontal) is seen: such pixels have depth 0 and a dark colour.
    """
    camera = camera or SimCamera()
    tab, rays, pix, hit_cell = _view(house, x, y, heading_rad, camera, max_range_m)
    depth = (pix.dist * rays.cos_col[:, None]).astype(np.float32)

    surface = np.take(tab.surface, hit_cell)
    furniture = pix.hit & (surface >= SURFACE_MAIN)
    semantic = (np.take(tab.semantic, hit_cell) * furniture - ~furniture).astype(np.int16)
    known = semantic >= 0
    instance = (np.take(tab.instance, hit_cell) * known - ~known).astype(np.int32)

    def rgb() -> np.ndarray:  # made when first read: most steps never look at colour
        return _image(_colours(tab, rays, pix, x, y, hit_cell, surface, furniture, camera.height_m))

    return Observation(
        rgb=rgb,
        depth=_image(depth),
        semantic=_image(semantic),
        instance=_image(instance),
    )


def render_surfaces(
    house: House,
    x: float,
    y: float,
    heading_rad: float,
    camera: SimCamera | None = None,
    max_range_m: float = DEFAULT_MAX_RANGE_M,
) -> tuple[np.ndarray, np.ndarray]:
    """What each pixel of render's view sees, for analyses of the looks: (surface, object),
    (H, W) each, rows top-down. surface: uint8 SURFACE_* id of the cell it meets (the floor,
    a wall, a door frame, a furniture part), SURFACE_NONE where it sees the ceiling or nothing;
    object: int32 id of the piece of furniture it sees (targets and the rest), -1 elsewhere."""
    tab, _, pix, hit_cell = _view(house, x, y, heading_rad, camera or SimCamera(), max_range_m)
    surface = np.where(pix.hit, np.take(tab.surface, hit_cell), SURFACE_NONE).astype(np.uint8)
    furniture = surface >= SURFACE_MAIN
    furniture &= surface != SURFACE_NONE
    instance = np.where(furniture, np.take(tab.instance, hit_cell), -1).astype(np.int32)
    return _image(surface), _image(instance)


def _view(
    house: House, x: float, y: float, heading_rad: float, camera: SimCamera, max_range_m: float
) -> tuple[_Tables, _Rays, _Pixels, np.ndarray]:
    """The house's tables, the cast rays, the pixels they reach and the cell each pixel hits."""
    tab = _tables(house)
    rays = _cast(tab, house, x, y, heading_rad, camera, max_range_m)
    pix = _pixels(rays, camera, max_range_m, house.resolution_m)
    return tab, rays, pix, np.take(rays.cell, pix.seg)


def _image(a: np.ndarray) -> np.ndarray:
    """(cols, rows bottom-up) -> (rows top-down, cols)."""
    return np.ascontiguousarray(np.swapaxes(a, 0, 1)[::-1])


def _cast(
    tab: _Tables,
    house: House,
    x: float,
    y: float,
    heading_rad: float,
    camera: SimCamera,
    max_range_m: float,
) -> _Rays:
    """The rays of the image columns from world (x, y), walked out to max_range_m."""
    res = house.resolution_m
    cols = camera.width
    f = camera.focal_px
    px = (x - house.origin_xy[0]) / res
    py = (y - house.origin_xy[1]) / res

    du = np.arange(cols) + 0.5 - cols / 2.0
    angle = heading_rad - np.arctan2(du, f)  # image columns run clockwise
    dx, dy = np.cos(angle), np.sin(angle)
    cos_col = f / np.hypot(f, du)

    limits = [r / res for r in _STAGES_M if r < max_range_m] + [max_range_m / res]
    t_in, t_out, col, cell, top = _walk_staged(tab, px, py, dx, dy, limits)
    t_in_m, t_out_m = t_in * np.float32(res), t_out * np.float32(res)
    return _Rays(dx, dy, cos_col, t_in, t_in_m, t_out_m, col, cell, top)


def _pixels(rays: _Rays, camera: SimCamera, max_range_m: float, res: float) -> _Pixels:
    """Which cell each pixel sees (the first whose occluding slope reaches the pixel's), and
    where its ray meets it: the front face, the top of a low box, or else the ceiling."""
    cols, rows = camera.width, camera.height
    f = camera.focal_px
    cam_h = camera.height_m
    length = rays.t_in.shape[1]
    top, t_in_m, t_out_m = rays.top, rays.t_in_m, rays.t_out_m

    # Occluding slope of each cell along the ray, then its running maximum.
    rise = top - np.float32(cam_h)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(rise >= 0, rise / t_in_m, rise / t_out_m)
    slope[~(rays.t_in < max_range_m / res)] = -_SLOPE_CLIP  # zero-length ends past the range
    np.clip(slope, -_SLOPE_CLIP, _SLOPE_CLIP, out=slope)
    occlude = np.maximum.accumulate(slope, axis=1)

    # Pixel j of a column (j = 0 the bottom row) has slope (j + 0.5 - rows / 2) * c, so the
    # rows a cell hides, counted from the bottom, follow from its occluding slope alone.
    c = rays.cos_col / f
    counts = np.floor(occlude / c[:, None].astype(np.float32) + (rows / 2.0 - 0.5)) + 1
    counts = np.clip(counts, 0, rows).astype(np.intp)
    taken = np.diff(counts, axis=1, prepend=0)
    hit = np.arange(rows)[None, :] < counts[:, -1:]
    first = (np.arange(cols) * length)[:, None]
    seg = np.broadcast_to(first, (cols, rows)).copy()  # misses point at a harmless segment
    seg[hit] = np.repeat(np.arange(cols * length), taken.ravel())
    pix_slope = ((np.arange(rows) + 0.5 - rows / 2.0)[None, :] * c[:, None]).astype(np.float32)

    # Where each pixel's ray meets its cell: the front face, or the top of a low box.
    h_hit = np.take(top, seg)
    tin = np.take(t_in_m, seg)
    on_top = hit & (pix_slope * tin > h_hit - cam_h)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.clip((h_hit - cam_h) / pix_slope, tin, np.take(t_out_m, seg))
        t_ceiling = (WALL_HEIGHT_M - cam_h) / pix_slope
    ceiling = ~hit & (pix_slope > 0) & (t_ceiling <= max_range_m)
    dist = np.where(on_top, t_top, tin) * hit + np.where(ceiling, t_ceiling, 0.0)
    return _Pixels(seg, first, hit, pix_slope, h_hit, tin, on_top, ceiling, dist)


def _colours(
    tab: _Tables,
    rays: _Rays,
    pix: _Pixels,
    x: float,
    y: float,
    hit_cell: np.ndarray,
    surface: np.ndarray,
    furniture: np.ndarray,
    cam_h: float,
) -> np.ndarray:
    """(cols, rows bottom-up, 3) uint8 colour of every pixel, shaded."""
    seg, dist = pix.seg, pix.dist
    # The palette index of every pixel (its kinds are exclusive), then one lookup. A wall
    # shows the colour of the room the ray comes from: the cell before the hit.
    face = pix.hit & ~pix.on_top
    prev_seg = np.maximum(seg - 1, pix.first)
    room = np.take(tab.room, hit_cell) % (tab.n_rooms + 1)  # -1 -> the fallback row
    floor = pix.on_top & (pix.h_hit <= 0.0)
    wall = face & (surface == SURFACE_WALL)
    frame = face & (surface == SURFACE_FRAME)
    texel = _texel(tab, room, x + dist * rays.dx[:, None], y + dist * rays.dy[:, None])
    object_id = np.take(tab.instance, hit_cell) % (tab.n_objects + 1)
    part = (surface == SURFACE_ACCENT) + 2 * (surface == SURFACE_TRIM)
    prev_room = np.take(tab.room, np.take(rays.cell, prev_seg)) % (tab.n_rooms + 1)
    index = floor * texel + furniture * (tab.base_object + 3 * object_id + part)
    index += wall * prev_room + frame * tab.base_frame + pix.ceiling * tab.base_ceiling
    index += ~(floor | furniture | wall | frame | pix.ceiling) * tab.base_none
    x_face = np.take(rays.col, seg) != np.take(rays.col, prev_seg)
    gain = None
    if tab.textures is not None:
        fi = np.flatnonzero(furniture)
        ray, slope = fi // seg.shape[1], pix.pix_slope.ravel()[fi]
        dx, dy, d = np.take(rays.dx, ray), np.take(rays.dy, ray), dist.ravel()[fi]
        obj, top = object_id.ravel()[fi], pix.on_top.ravel()[fi]
        z = cam_h + slope * pix.tin.ravel()[fi]
        hx, hy, h = x + d * dx, y + d * dy, pix.h_hit.ravel()[fi]
        slot, gain, beneath = tab.textures.shade(
            obj, part.ravel()[fi], top, hx, hy, x_face.ravel()[fi], z, h
        )
        index.ravel()[fi] = tab.base_object + 3 * obj + slot
        # Between legs: the floor in the shade beneath the piece, where the ray meets it.
        to_floor = cam_h / -np.minimum(slope[beneath], -1e-6)
        bx, by = x + to_floor * dx[beneath], y + to_floor * dy[beneath]
        index.ravel()[fi[beneath]] = _texel(tab, room.ravel()[fi[beneath]], bx, by)
    rgb = np.take(tab.palette, index, axis=0)
    if gain is not None:
        rgb.reshape(-1, 3)[fi] *= gain[:, None]

    # Shading so that geometry reads: faces across x lit more than faces across y, a dark
    # skirting at the foot of walls, everything dimmer with distance.
    shade = 1.0 - face * np.where(x_face, 0.1, 0.28).astype(np.float32)
    shade *= 1.0 - 0.4 * (wall & (cam_h + pix.pix_slope * pix.tin < 0.08))
    shade /= 1.0 + 0.06 * dist
    rgb *= shade[..., None]
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _texel(tab: _Tables, room: np.ndarray, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
    """Palette index of the floor texel of room (index, -1 -> fallback already folded) at
    world (wx, wy) metres."""
    wx = wx / np.take(tab.period_x, room)
    wy = wy / np.take(tab.period_y, room)
    tu = np.minimum(((wx - np.floor(wx)) * _TEXELS).astype(np.intp), _TEXELS - 1)
    tv = np.minimum(((wy - np.floor(wy)) * _TEXELS).astype(np.intp), _TEXELS - 1)
    return tab.base_floor + (room * _TEXELS + tv) * _TEXELS + tu


def _walk_staged(
    tab: _Tables, px: float, py: float, dx: np.ndarray, dy: np.ndarray, limits: list[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells each column's ray passes up to limits[-1] (cells), in order, cut after the
    last column's first full-height wall: (t_in, t_out, col, cell, top), each (cols, L).

    Nothing behind a column's first wall can be seen, so the rays are walked in stages, out to
    each of limits in turn, and each stage only for the columns still open; a closed column's
    share of a later stage is padding that hides nothing (top = -inf).
    """
    cols = dx.shape[0]
    parts = []
    open_cols = np.arange(cols)
    first_wall = np.full(cols, -1)  # index of each column's first wall, once met
    done = 0  # segments so far
    start = 0.0
    for limit in limits:
        part = _walk(tab, px, py, dx[open_cols], dy[open_cols], start, limit)
        if len(open_cols) < cols:
            padded = []
            for a, pad in zip(part, (start, start, 0, 0, -np.inf)):
                full = np.full((cols, a.shape[1]), pad, dtype=a.dtype)
                full[open_cols] = a
                padded.append(full)
            part = tuple(padded)
        parts.append(part)
        walls = part[4][open_cols] >= WALL_HEIGHT_M - 1e-3
        met = walls.any(axis=1)
        first_wall[open_cols[met]] = done + walls[met].argmax(axis=1)
        done += part[0].shape[1]
        open_cols = open_cols[~met]
        start = limit
        if len(open_cols) == 0:
            break
    merged = [np.concatenate(arrays, axis=1) for arrays in zip(*parts)]
    if len(open_cols) == 0:
        length = int(first_wall.max()) + 1
        merged = [a[:, :length] for a in merged]
    t_in, t_out, col, cell, top = merged
    return t_in, t_out, col, cell, top


def _walk(
    tab: _Tables,
    px: float,
    py: float,
    dx: np.ndarray,
    dy: np.ndarray,
    start: float,
    stop: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells rays from (px, py) with directions (dx, dy) pass between distances start
    and stop (cells), in order: (t_in, t_out, col, cell, top), each (rays, L): entry and exit
    distances (float32 cells), grid column, flat cell index and the cell's top height (m).
    The cell between two consecutive grid-line crossings is the one holding their midpoint."""
    n = math.ceil(stop - start) + 2
    k = np.arange(n, dtype=np.float32)
    crossings = np.concatenate([_crossings(px, dx, k, start), _crossings(py, dy, k, start)], axis=1)
    # No ray crosses more than (stop - start)(|dx| + |dy|) <= 1.42 (stop - start) lines.
    length = min(2 * n, math.ceil(1.42 * (stop - start)) + 3)
    t_out = np.sort(crossings, axis=1)[:, :length]
    np.clip(t_out, np.float32(start), np.float32(stop), out=t_out)
    t_in = np.empty_like(t_out)
    t_in[:, 0] = start
    t_in[:, 1:] = t_out[:, :-1]
    mid = 0.5 * (t_in + t_out)
    col = np.floor(mid * dx[:, None].astype(np.float32) + np.float32(px)).astype(np.intp)
    row = np.floor(mid * dy[:, None].astype(np.float32) + np.float32(py)).astype(np.intp)
    np.clip(col, 0, tab.grid_w - 1, out=col)
    np.clip(row, 0, tab.grid_h - 1, out=row)
    cell = row * tab.grid_w + col
    return t_in, t_out, col, cell, np.take(tab.height, cell)


def _crossings(p: float, d: np.ndarray, k: np.ndarray, start: float) -> np.ndarray:
    """(rays, n) float32 distances (cells) along rays from p, direction components d, to
    their first n crossings of integer grid lines on that axis at or beyond start; huge
    where d is 0."""
    d = np.where(np.abs(d) < 1e-9, 1e-9, d)
    step = np.abs(1.0 / d)
    first = (np.where(d > 0, math.floor(p) + 1.0, math.floor(p)) - p) / d  # >= 0
    skip = np.maximum(np.ceil((start - first) / step), 0.0)
    first = first + skip * step
    return first.astype(np.float32)[:, None] + step.astype(np.float32)[:, None] * k
