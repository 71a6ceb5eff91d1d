"""Procedural furnished rooms: walls, floor, ceiling and furniture as axis-aligned boxes with materials."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Raw label ids written into label-filt images; our TSV maps them to nyu40 ids (several raw ids per class,
# as in ScanNet, where e.g. 'chair' and 'office chair' are separate raw categories).
RAW_CATEGORIES = [
    # raw id, raw category, nyu40 id, nyu40 class
    (1, "wall", 1, "wall"), (2, "floor", 2, "floor"), (3, "cabinet", 3, "cabinet"),
    (4, "kitchen cabinet", 3, "cabinet"), (5, "bed", 4, "bed"), (6, "chair", 5, "chair"),
    (7, "office chair", 5, "chair"), (8, "sofa", 6, "sofa"), (9, "table", 7, "table"),
    (10, "coffee table", 7, "table"), (11, "door", 8, "door"), (12, "window", 9, "window"),
    (13, "bookshelf", 10, "bookshelf"), (14, "picture", 11, "picture"), (15, "counter", 12, "counter"),
    (16, "desk", 14, "desk"), (17, "curtain", 16, "curtain"), (18, "refrigerator", 24, "refridgerator"),
    (19, "shower curtain", 28, "shower curtain"), (20, "toilet", 33, "toilet"), (21, "sink", 34, "sink"),
    (22, "bathtub", 36, "bathtub"), (23, "ottoman", 39, "otherfurniture"), (24, "piano", 39, "otherfurniture"),
    (25, "ceiling", 22, "ceiling"), (26, "box", 40, "otherprop"), (27, "lamp", 35, "lamp"),
]
RAW = {name: raw for raw, name, _, _ in RAW_CATEGORIES}

# Surface patterns the renderer knows.
PATTERNS = ("noise", "planks", "tiles", "wallpaper", "fabric", "glass", "picture", "shelves", "panel")
PATTERN = {name: i for i, name in enumerate(PATTERNS)}


@dataclass
class Material:
    colour: tuple[float, float, float]  # base albedo, 0..1
    pattern: str = "noise"
    scale: float = 1.0  # pattern size multiplier
    contrast: float = 0.5
    seed: int = 0


@dataclass
class Box:
    lo: np.ndarray  # (3,) world metres
    hi: np.ndarray  # (3,)
    raw_id: int
    material: Material
    group: int = 0


@dataclass
class Room:
    size: np.ndarray  # (3,) x, y extent and height; the room spans [0, size]
    boxes: list[Box]
    wall: Material
    floor: Material
    ceiling: Material
    kind: str = "room"
    free_centre: np.ndarray = field(default_factory=lambda: np.zeros(2))
    free_radii: np.ndarray = field(default_factory=lambda: np.ones(2))


class _Placer:
    """Keeps furniture footprints apart, off the camera's free zone, and wall items apart per wall."""

    def __init__(self, rng: np.random.Generator, size: np.ndarray, centre: np.ndarray, radii: np.ndarray):
        self.rng, self.size, self.centre, self.radii = rng, size, centre, radii
        self.footprints: list[tuple[np.ndarray, np.ndarray]] = []
        self.wall_spans: dict[int, list[tuple[float, float, float, float]]] = {w: [] for w in range(4)}
        self.boxes: list[Box] = []
        self.group = 0

    def _free_zone_hit(self, lo, hi, margin=0.35) -> bool:
        # closest point of the footprint to the ellipse centre, in ellipse-normalised coordinates
        closest = np.clip(self.centre, lo, hi)
        d = (closest - self.centre) / (self.radii + margin)
        return float(np.sum(d * d)) < 1.0

    def fits(self, lo, hi, gap=0.08) -> bool:
        if np.any(lo < 0.02) or np.any(hi > self.size[:2] - 0.02) or self._free_zone_hit(lo, hi):
            return False
        return all(np.any(hi + gap <= a) or np.any(b + gap <= lo) for a, b in self.footprints)

    def add(self, parts: list[tuple[np.ndarray, np.ndarray, str, Material]]) -> None:
        for lo, hi, raw, material in parts:
            self.boxes.append(Box(np.asarray(lo, float), np.asarray(hi, float), RAW[raw], material, self.group))
        self.group += 1

    def against_wall(self, width: float, depth: float, tries: int = 60):
        """A footprint (lo, hi, wall, facing) of width x depth with its back against a random wall."""
        sx, sy = self.size[:2]
        for _ in range(tries):
            wall = int(self.rng.integers(4))
            along = sx if wall in (0, 1) else sy
            if width > along - 0.2:
                continue
            a = self.rng.uniform(0.05, along - width - 0.05)
            if wall == 0:  # y = 0
                lo, hi = np.array([a, 0.03]), np.array([a + width, 0.03 + depth])
            elif wall == 1:  # y = sy
                lo, hi = np.array([a, sy - 0.03 - depth]), np.array([a + width, sy - 0.03])
            elif wall == 2:  # x = 0
                lo, hi = np.array([0.03, a]), np.array([0.03 + depth, a + width])
            else:  # x = sx
                lo, hi = np.array([sx - 0.03 - depth, a]), np.array([sx - 0.03, a + width])
            if self.fits(lo, hi) and not self._covers_door(wall, a, a + width):
                self.footprints.append((lo, hi))
                return lo, hi, wall
        return None

    def _covers_door(self, wall: int, a0: float, a1: float) -> bool:
        return any(z0 <= 0.0 and a0 < b1 + 0.1 and b0 < a1 + 0.1 for b0, b1, z0, _ in self.wall_spans[wall])

    def free_standing(self, width: float, depth: float, tries: int = 80):
        sx, sy = self.size[:2]
        for _ in range(tries):
            w, d = (width, depth) if self.rng.random() < 0.5 else (depth, width)
            lo = np.array([self.rng.uniform(0.1, sx - w - 0.1), self.rng.uniform(0.1, sy - d - 0.1)])
            hi = lo + [w, d]
            if self.fits(lo, hi, gap=0.25):
                self.footprints.append((lo, hi))
                return lo, hi
        return None

    def on_wall(self, width: float, z0: float, z1: float, thickness: float, tries: int = 60):
        """A slab on a random wall: (lo3, hi3) spanning width along the wall, z0..z1 in height."""
        sx, sy = self.size[:2]
        for _ in range(tries):
            wall = int(self.rng.integers(4))
            along = sx if wall in (0, 1) else sy
            if width > along - 0.3:
                continue
            a = self.rng.uniform(0.15, along - width - 0.15)
            if any(a < b1 + 0.1 and b0 < a + width + 0.1 and z0 < c1 and c0 < z1
                   for b0, b1, c0, c1 in self.wall_spans[wall]):
                continue
            # nothing standing against the wall may cover it
            if wall == 0:
                lo, hi = [a, 0.0, z0], [a + width, thickness, z1]
            elif wall == 1:
                lo, hi = [a, sy - thickness, z0], [a + width, sy, z1]
            elif wall == 2:
                lo, hi = [0.0, a, z0], [thickness, a + width, z1]
            else:
                lo, hi = [sx - thickness, a, z0], [sx, a + width, z1]
            lo, hi = np.array(lo), np.array(hi)
            self.wall_spans[wall].append((a, a + width, z0, z1))
            return lo, hi, wall
        return None


def _colour(rng, base, jitter=0.12):
    return tuple(float(np.clip(c + rng.uniform(-jitter, jitter), 0.05, 0.95)) for c in base)


def _material(rng, base, pattern, scale=1.0, contrast=0.5, jitter=0.12):
    return Material(_colour(rng, base, jitter), pattern, scale * rng.uniform(0.8, 1.25),
                    contrast * rng.uniform(0.8, 1.2), int(rng.integers(1 << 30)))


# Furniture finishes, unlike any floor: lacquered walnut, cherry, white, black and birch laminates (colour, pattern,
# pattern scale). Floors are wide light boards, carpets or tiles, so no class shares its look with the floor.
FURNITURE_FINISHES = [((0.3, 0.19, 0.12), "noise", 0.6), ((0.48, 0.2, 0.13), "noise", 0.6),
                      ((0.86, 0.86, 0.83), "noise", 1.5), ((0.14, 0.14, 0.15), "noise", 1.5),
                      ((0.72, 0.58, 0.4), "planks", 0.35)]


def _finish(rng, contrast=0.4) -> Material:
    colour, pattern, scale = FURNITURE_FINISHES[int(rng.integers(len(FURNITURE_FINISHES)))]
    return _material(rng, colour, pattern, scale, contrast, jitter=0.06)


def _floor(rng, kind: str) -> Material:
    """Tiles in bathrooms and kitchens; elsewhere wide light-oak boards (half the rooms) or a muted carpet."""
    if kind in ("bathroom", "kitchen"):
        base = (0.78, 0.77, 0.74) if rng.random() < 0.6 else (0.62, 0.42, 0.34)
        return _material(rng, base, "tiles", 1.0, 0.6, 0.06)
    if rng.random() < 0.5:
        return _material(rng, (0.74, 0.6, 0.44), "planks", 1.6, 0.5, 0.06)
    carpet = ((0.45, 0.47, 0.5), (0.36, 0.4, 0.5), (0.6, 0.56, 0.48), (0.42, 0.5, 0.42))[int(rng.integers(4))]
    return _material(rng, carpet, "noise", 0.5, 0.25, 0.05)


def _legs(lo, hi, top_z, t=0.05):
    return [([lo[0], lo[1], 0.0], [lo[0] + t, lo[1] + t, top_z]),
            ([hi[0] - t, lo[1], 0.0], [hi[0], lo[1] + t, top_z]),
            ([lo[0], hi[1] - t, 0.0], [lo[0] + t, hi[1], top_z]),
            ([hi[0] - t, hi[1] - t, 0.0], [hi[0], hi[1], top_z])]


def _back_side(lo, hi, wall, thickness):
    """The strip of a footprint that touches its wall."""
    lo, hi = lo.copy(), hi.copy()
    if wall == 0:
        hi[1] = lo[1] + thickness
    elif wall == 1:
        lo[1] = hi[1] - thickness
    elif wall == 2:
        hi[0] = lo[0] + thickness
    else:
        lo[0] = hi[0] - thickness
    return lo, hi


# --- furniture builders: each places one item and returns nothing if it did not fit --------------------
def add_bed(p: _Placer):
    # long side against the wall (rooms are too small for a bed sticking out into the middle)
    spot = p.against_wall(p.rng.uniform(1.95, 2.1), p.rng.uniform(1.3, 1.6))
    if spot is None:
        return
    lo, hi, wall = spot
    wood = _finish(p.rng)
    sheet = _material(p.rng, p.rng.uniform(0.3, 0.9, 3), "fabric", 1.0, 0.6, 0.0)
    along = 0 if wall in (0, 1) else 1
    blo, bhi = lo.copy(), hi.copy()
    bhi[along] = lo[along] + 0.08
    p.add([([*lo, 0.0], [*hi, 0.3], "bed", wood), ([*lo, 0.3], [*hi, 0.55], "bed", sheet),
           ([*blo, 0.0], [*bhi, 1.05], "bed", wood)])


def add_against_wall_box(p: _Placer, raw: str, w, d, h, base, pattern, contrast=0.5):
    spot = p.against_wall(p.rng.uniform(*w), p.rng.uniform(*d))
    if spot is None:
        return None
    lo, hi, wall = spot
    height = p.rng.uniform(*h)
    p.add([([*lo, 0.0], [*hi, height], raw, _material(p.rng, base, pattern, contrast=contrast))])
    return lo, hi, wall, height


def add_table(p: _Placer, raw="table", with_chairs=True):
    spot = p.free_standing(p.rng.uniform(0.9, 1.6), p.rng.uniform(0.7, 0.95))
    if spot is None:
        return
    lo, hi = spot
    top = p.rng.uniform(0.7, 0.78)
    wood = _finish(p.rng)
    p.add([([*lo, top - 0.04], [*hi, top], raw, wood)] +
          [(a, b, raw, wood) for a, b in _legs(lo, hi, top - 0.04)])
    if with_chairs:
        for side in range(4):
            if p.rng.random() < 0.6:
                add_chair_beside(p, lo, hi, side)


def add_chair_beside(p: _Placer, tlo, thi, side):
    s = p.rng.uniform(0.42, 0.5)
    mid = (tlo + thi) / 2
    if side == 0:
        lo = np.array([mid[0] - s / 2, tlo[1] - s - 0.12])
    elif side == 1:
        lo = np.array([mid[0] - s / 2, thi[1] + 0.12])
    elif side == 2:
        lo = np.array([tlo[0] - s - 0.12, mid[1] - s / 2])
    else:
        lo = np.array([thi[0] + 0.12, mid[1] - s / 2])
    hi = lo + s
    if not p.fits(lo, hi, gap=0.02):
        return
    p.footprints.append((lo, hi))
    add_chair_parts(p, lo, hi, side)


def add_chair_parts(p: _Placer, lo, hi, side, raw="chair"):
    seat = 0.45
    frame = _material(p.rng, p.rng.uniform(0.15, 0.7, 3), "noise", 0.6, 0.6)
    cushion = _material(p.rng, p.rng.uniform(0.2, 0.9, 3), "fabric", 0.8, 0.6, 0.0)
    # the back is on the side away from the table
    blo, bhi = lo.copy(), hi.copy()
    if side == 0:
        bhi[1] = lo[1] + 0.06
    elif side == 1:
        blo[1] = hi[1] - 0.06
    elif side == 2:
        bhi[0] = lo[0] + 0.06
    else:
        blo[0] = hi[0] - 0.06
    p.add([([*lo, seat - 0.06], [*hi, seat], raw, cushion), ([*blo, seat], [*bhi, seat + 0.45], raw, frame)] +
          [(a, b, raw, frame) for a, b in _legs(lo, hi, seat - 0.06, 0.04)])


def add_desk(p: _Placer):
    spot = p.against_wall(p.rng.uniform(1.1, 1.6), p.rng.uniform(0.6, 0.75))
    if spot is None:
        return
    lo, hi, wall = spot
    top = 0.74
    wood = _finish(p.rng)
    sides = ([lo, [lo[0] + 0.04, hi[1]]], [[hi[0] - 0.04, lo[1]], hi]) if wall in (0, 1) else \
        ([lo, [hi[0], lo[1] + 0.04]], [[lo[0], hi[1] - 0.04], hi])
    p.add([([*lo, top - 0.03], [*hi, top], "desk", wood)] +
          [([*np.asarray(a), 0.0], [*np.asarray(b), top - 0.03], "desk", wood) for a, b in sides] +
          [([*lo, top], [*lo + 0.3, top + 0.2], "box", _material(p.rng, (0.3, 0.3, 0.35), "noise"))])
    # an office chair in front of the desk
    s = 0.5
    mid = (lo + hi) / 2
    offsets = {0: (0, hi[1] - lo[1] + 0.05), 1: (0, -(s + 0.05)), 2: (hi[0] - lo[0] + 0.05, 0), 3: (-(s + 0.05), 0)}
    off = np.array(offsets[wall], float)
    clo = np.array([mid[0] - s / 2, lo[1]]) + off if wall in (0, 1) else np.array([lo[0], mid[1] - s / 2]) + off
    if p.fits(clo, clo + s, gap=0.02):
        p.footprints.append((clo, clo + s))
        add_chair_parts(p, clo, clo + s, {0: 1, 1: 0, 2: 3, 3: 2}[wall], raw="office chair")


def add_sofa(p: _Placer):
    spot = p.against_wall(p.rng.uniform(1.6, 2.3), p.rng.uniform(0.8, 0.95))
    if spot is None:
        return
    lo, hi, wall = spot
    fabric = _material(p.rng, p.rng.uniform(0.2, 0.8, 3), "fabric", 1.2, 0.6, 0.0)
    blo, bhi = _back_side(lo, hi, wall, 0.2)
    along = 0 if wall in (0, 1) else 1
    alo, ahi = lo.copy(), hi.copy()
    ahi[along] = lo[along] + 0.18
    blo2, bhi2 = lo.copy(), hi.copy()
    blo2[along] = hi[along] - 0.18
    p.add([([*lo, 0.0], [*hi, 0.42], "sofa", fabric), ([*blo, 0.42], [*bhi, 0.85], "sofa", fabric),
           ([*alo, 0.42], [*ahi, 0.62], "sofa", fabric), ([*blo2, 0.42], [*bhi2, 0.62], "sofa", fabric)])


def add_bookshelf(p: _Placer):
    add_against_wall_box(p, "bookshelf", (0.7, 1.2), (0.3, 0.4), (1.6, 2.1), (0.5, 0.35, 0.2), "shelves", 0.8)


def add_cabinet(p: _Placer, raw="cabinet"):
    add_against_wall_box(p, raw, (0.5, 1.2), (0.4, 0.55), (0.5, 1.1), p.rng.uniform(0.3, 0.8, 3), "panel", 0.6)


def add_counter(p: _Placer):
    placed = add_against_wall_box(p, "counter", (1.6, 2.6), (0.6, 0.65), (0.88, 0.92), (0.75, 0.75, 0.72), "tiles")
    if placed is not None and p.rng.random() < 0.8:
        lo, hi, wall, height = placed
        c = (lo + hi) / 2
        p.add([([c[0] - 0.25, c[1] - 0.2, height], [c[0] + 0.25, c[1] + 0.2, height + 0.04], "sink",
                _material(p.rng, (0.85, 0.85, 0.88), "noise", 0.5, 0.4, 0.05))])


def add_fridge(p: _Placer):
    add_against_wall_box(p, "refrigerator", (0.6, 0.8), (0.6, 0.7), (1.7, 1.9), (0.88, 0.88, 0.9), "panel", 0.5)


def add_toilet(p: _Placer):
    spot = p.against_wall(0.4, 0.65)
    if spot is None:
        return
    lo, hi, wall = spot
    ceramic = _material(p.rng, (0.92, 0.92, 0.9), "noise", 0.7, 0.35, 0.03)
    blo, bhi = _back_side(lo, hi, wall, 0.18)
    p.add([([*lo, 0.0], [*hi, 0.42], "toilet", ceramic), ([*blo, 0.42], [*bhi, 0.8], "toilet", ceramic)])


def add_bathtub(p: _Placer):
    placed = add_against_wall_box(p, "bathtub", (1.5, 1.7), (0.7, 0.8), (0.5, 0.58), (0.9, 0.9, 0.92), "noise", 0.35)
    if placed is None:
        return
    lo, hi, wall, height = placed
    along = 0 if wall in (0, 1) else 1
    clo, chi = lo.copy(), hi.copy()
    # a shower curtain on the open long side
    if wall == 0:
        clo[1] = hi[1] - 0.03
    elif wall == 1:
        chi[1] = lo[1] + 0.03
    elif wall == 2:
        clo[0] = hi[0] - 0.03
    else:
        chi[0] = lo[0] + 0.03
    chi[along] = clo[along] + (hi[along] - lo[along]) * 0.6
    p.add([([*clo, height + 0.1], [*chi, 1.95], "shower curtain",
            _material(p.rng, p.rng.uniform(0.3, 0.9, 3), "fabric", 1.5, 0.7, 0.0))])


def add_sink_cabinet(p: _Placer):
    placed = add_against_wall_box(p, "cabinet", (0.6, 0.9), (0.45, 0.5), (0.8, 0.85), (0.8, 0.78, 0.7), "panel")
    if placed is not None:
        lo, hi, wall, height = placed
        c = (lo + hi) / 2
        p.add([([c[0] - 0.2, c[1] - 0.15, height], [c[0] + 0.2, c[1] + 0.15, height + 0.12], "sink",
                _material(p.rng, (0.93, 0.93, 0.95), "noise", 0.5, 0.3, 0.03))])


def add_ottoman(p: _Placer):
    spot = p.free_standing(p.rng.uniform(0.45, 0.7), p.rng.uniform(0.45, 0.7))
    if spot is not None:
        lo, hi = spot
        p.add([([*lo, 0.0], [*hi, 0.42], "ottoman", _material(p.rng, p.rng.uniform(0.2, 0.8, 3), "fabric"))])


def add_piano(p: _Placer):
    add_against_wall_box(p, "piano", (1.4, 1.55), (0.55, 0.62), (1.15, 1.3), (0.08, 0.08, 0.1), "panel", 0.9)


def add_door(p: _Placer):
    spot = p.on_wall(p.rng.uniform(0.85, 0.95), 0.0, 2.05, 0.05)
    if spot is not None:
        lo, hi, _ = spot
        p.add([(lo, hi, "door", _material(p.rng, p.rng.uniform(0.35, 0.85, 3), "panel", 1.0, 0.7))])


def add_window(p: _Placer, curtains: bool):
    width, sill = p.rng.uniform(0.9, 1.6), p.rng.uniform(0.8, 1.0)
    top = min(sill + p.rng.uniform(1.0, 1.3), 2.3)
    spot = p.on_wall(width + (0.7 if curtains else 0.0), sill - 0.05, top + 0.3, 0.04)
    if spot is None:
        return
    lo, hi, wall = spot
    along = 0 if wall in (0, 1) else 1
    wlo, whi = lo.copy(), hi.copy()
    wlo[2], whi[2] = sill, top
    if curtains:
        wlo[along] += 0.35
        whi[along] -= 0.35
    p.add([(wlo, whi, "window", _material(p.rng, (0.75, 0.85, 0.95), "glass", 1.0, 0.8, 0.05))])
    if curtains:
        fabric = _material(p.rng, p.rng.uniform(0.3, 0.9, 3), "fabric", 1.4, 0.6, 0.0)
        for side in (0, 1):
            clo, chi = lo.copy(), hi.copy()
            clo[2], chi[2] = sill - 0.05, top + 0.3
            # a curtain hangs a little in front of the wall
            depth_axis = 1 - along
            inward = 1.0 if (wall in (0, 2)) else -1.0
            if inward > 0:
                clo[depth_axis], chi[depth_axis] = lo[depth_axis] + 0.02, lo[depth_axis] + 0.09
            else:
                clo[depth_axis], chi[depth_axis] = hi[depth_axis] - 0.09, hi[depth_axis] - 0.02
            if side == 0:
                chi[along] = lo[along] + 0.4
            else:
                clo[along] = hi[along] - 0.4
            p.add([(clo, chi, "curtain", fabric)])


def add_picture(p: _Placer):
    w, h = p.rng.uniform(0.35, 1.0), p.rng.uniform(0.3, 0.75)
    z0 = p.rng.uniform(1.2, 1.6)
    spot = p.on_wall(w, z0, z0 + h, 0.03)
    if spot is not None:
        lo, hi, _ = spot
        p.add([(lo, hi, "picture", _material(p.rng, p.rng.uniform(0.2, 0.8, 3), "picture", 1.0, 1.0, 0.0))])


def add_wall_cabinet(p: _Placer):
    spot = p.on_wall(p.rng.uniform(0.8, 1.6), 1.5, 2.2, 0.35)
    if spot is not None:
        lo, hi, _ = spot
        p.add([(lo, hi, "kitchen cabinet", _material(p.rng, (0.8, 0.75, 0.65), "panel", 1.0, 0.6))])


ROOM_KINDS = {
    # kind: (size range x, size range y, builders with repeat counts)
    "bedroom": ((4.6, 6.0), (4.4, 5.5), [(add_bed, 1), (add_cabinet, 2), (add_desk, 1), (add_bookshelf, 1),
                                         (add_ottoman, 1)]),
    "office": ((5.0, 7.0), (4.0, 6.0), [(add_desk, 3), (add_bookshelf, 2), (add_cabinet, 2), (add_table, 1),
                                        (add_piano, 0)]),
    "living": ((5.0, 6.5), (4.5, 6.0), [(add_sofa, 2), (add_table, 1), (add_bookshelf, 1), (add_cabinet, 1),
                                        (add_ottoman, 1), (add_piano, 1)]),
    "kitchen": ((4.5, 6.0), (4.0, 5.5), [(add_counter, 2), (add_fridge, 1), (add_table, 1), (add_cabinet, 1),
                                         (add_wall_cabinet, 2)]),
    "bathroom": ((3.2, 4.0), (3.0, 3.8), [(add_toilet, 1), (add_bathtub, 1), (add_sink_cabinet, 1),
                                          (add_cabinet, 1)]),
}


def sample_room(rng: np.random.Generator, kind: str) -> Room:
    """A furnished room of the given kind; the centre ellipse is kept free for the camera path."""
    (x0, x1), (y0, y1), builders = ROOM_KINDS[kind]
    size = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(2.6, 3.0)])
    centre = size[:2] / 2 + rng.uniform(-0.1, 0.1, 2)
    radii = np.maximum(size[:2] * rng.uniform(0.09, 0.13), 0.3)
    p = _Placer(rng, size, centre, radii)
    # wall items first, so furniture placed later does not hide doors
    add_door(p)
    for _ in range(int(rng.integers(1, 3))):
        add_window(p, curtains=kind != "bathroom" and rng.random() < 0.7)
    for build, count in builders:
        for _ in range(count):
            build(p)
    for _ in range(int(rng.integers(2, 5))):
        add_picture(p)
    wall = _material(rng, rng.uniform(0.55, 0.9, 3), "wallpaper", 1.0, 0.35, 0.0)
    floor = _floor(rng, kind)
    ceiling = _material(rng, (0.9, 0.9, 0.88), "noise", 2.0, 0.15, 0.02)
    return Room(size, p.boxes, wall, floor, ceiling, kind, centre, radii)
