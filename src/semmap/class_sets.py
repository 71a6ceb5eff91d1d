"""Class sets: the names and colours of a label space, 0 always "unlabelled" (ignored, never predicted).

`class_set(name, path)` gives scannet20 (the default: semmap.classes), nyu40 (NYUv2's 40 classes, ids as in NYUv2),
ade20k (the 150 classes of the ADE20K scene-parsing benchmark, ids 1..150, 0 = other) or a user's TSV file of
`id<TAB>name<TAB>r<TAB>g<TAB>b` rows (ids 1..K-1 in order; 0 may be listed as unlabelled or left out).
`mapping(source, target)` maps the class ids of one set onto another where a mapping is known (nyu40 -> scannet20).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from semmap.classes import CLASS_NAMES, PALETTE, colorize, nyu40_to_class_lut
from semmap.errors import ConfigError, DataError
from semmap.utils.io import read_text

UNLABELLED_NAME = "unlabelled"

NYU40_NAMES = (
    "wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door", "window", "bookshelf", "picture", "counter",
    "blinds", "desk", "shelves", "curtain", "dresser", "pillow", "mirror", "floor mat", "clothes", "ceiling", "books",
    "refrigerator", "television", "paper", "towel", "shower curtain", "box", "whiteboard", "person", "night stand",
    "toilet", "sink", "lamp", "bathtub", "bag", "otherstructure", "otherfurniture", "otherprop")

ADE20K_NAMES = (
    "wall", "building", "sky", "floor", "tree", "ceiling", "road", "bed", "windowpane", "grass", "cabinet", "sidewalk",
    "person", "earth", "door", "table", "mountain", "plant", "curtain", "chair", "car", "water", "painting", "sofa",
    "shelf", "house", "sea", "mirror", "rug", "field", "armchair", "seat", "fence", "desk", "rock", "wardrobe", "lamp",
    "bathtub", "railing", "cushion", "base", "box", "column", "signboard", "chest of drawers", "counter", "sand",
    "sink", "skyscraper", "fireplace", "refrigerator", "grandstand", "path", "stairs", "runway", "case", "pool table",
    "pillow", "screen door", "stairway", "river", "bridge", "bookcase", "blind", "coffee table", "toilet", "flower",
    "book", "hill", "bench", "countertop", "stove", "palm", "kitchen island", "computer", "swivel chair", "boat", "bar",
    "arcade machine", "hovel", "bus", "towel", "light", "truck", "tower", "chandelier", "awning", "streetlight",
    "booth", "television receiver", "airplane", "dirt track", "apparel", "pole", "land", "bannister", "escalator",
    "ottoman", "bottle", "buffet", "poster", "stage", "van", "ship", "fountain", "conveyer belt", "canopy", "washer",
    "plaything", "swimming pool", "stool", "barrel", "basket", "waterfall", "tent", "bag", "minibike", "cradle", "oven",
    "ball", "food", "step", "tank", "trade name", "microwave", "pot", "animal", "bicycle", "lake", "dishwasher",
    "screen", "blanket", "sculpture", "hood", "sconce", "vase", "traffic light", "tray", "ashcan", "fan", "pier",
    "crt screen", "plate", "monitor", "bulletin board", "shower", "radiator", "glass", "clock", "flag")


def spread_palette(count: int) -> np.ndarray:
    """(count, 3) uint8 colours far apart in hue (golden-ratio steps), alternating lightness and saturation."""
    colours = []
    for k in range(count):
        h = (k * 0.618033988749895) % 1.0
        light = (0.45, 0.62, 0.75)[k % 3]
        sat = (0.85, 0.6)[k // 3 % 2]
        colours.append([round(255 * v) for v in colorsys.hls_to_rgb(h, light, sat)])
    return np.array(colours, dtype=np.uint8).reshape(count, 3)


@dataclass(frozen=True)
class ClassSet:
    """names[k] and palette[k] (K,3) uint8 of class id k = 0..K-1; id 0 is "unlabelled"."""

    name: str
    names: tuple[str, ...]
    palette: np.ndarray

    def __post_init__(self):
        if len(self.names) < 2 or len(self.palette) != len(self.names):
            raise ValueError(f"class set {self.name}: {len(self.names)} names and {len(self.palette)} colours")

    @property
    def num_classes(self) -> int:
        return len(self.names)

    @property
    def kind(self) -> str:
        """The classes= name this set came from: "file" for a user's TSV (named file:<tsv>), else its name."""
        return self.name.split(":", 1)[0]

    def colorize(self, label) -> np.ndarray:
        """Class ids (H,W) -> (H,W,3) uint8 in this set's colours; ids outside the set are an error."""
        return colorize(label, self.palette)

    def record(self) -> dict:
        """What a checkpoint keeps of it."""
        return {"name": self.name, "names": list(self.names), "palette": self.palette.tolist()}


def with_unlabelled(name: str, names, palette=None) -> ClassSet:
    palette = spread_palette(len(names)) if palette is None else np.asarray(palette, dtype=np.uint8)
    return ClassSet(name, (UNLABELLED_NAME, *names), np.concatenate([np.zeros((1, 3), np.uint8), palette]))


SCANNET20 = ClassSet("scannet20", CLASS_NAMES, PALETTE)


def nyu40_palette() -> np.ndarray:
    """NYU ids that ScanNet's 20 keep take their ScanNet colour; the others spread colours."""
    lut, spread = nyu40_to_class_lut(41), spread_palette(40)
    return np.stack([PALETTE[lut[k]] if lut[k] else spread[k - 1] for k in range(1, 41)])


NYU40 = with_unlabelled("nyu40", NYU40_NAMES, nyu40_palette())
ADE20K = with_unlabelled("ade20k", ADE20K_NAMES)
BUILT_IN = {s.name: s for s in (SCANNET20, NYU40, ADE20K)}


def read_class_tsv(path: str | Path) -> ClassSet:
    """A TSV of `id name r g b` rows (ids 1..K-1 in order, 0 optional): the user's own class set."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "class file not found (classes=file classes.path=FILE: rows of id, name, r, g, b)")
    rows = {}
    for n, line in enumerate(read_text(path, "class file").splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.rstrip("\n").split("\t")
        if len(parts) != 5:
            raise DataError(path, f"line {n}: expected 5 tab-separated fields (id, name, r, g, b), found {len(parts)}")
        try:
            k, rgb = int(parts[0]), [int(v) for v in parts[2:]]
        except ValueError:
            raise DataError(path, f"line {n}: id and r, g, b must be integers") from None
        if k in rows:
            raise DataError(path, f"line {n}: class id {k} listed twice")
        if not all(0 <= v <= 255 for v in rgb) or k < 0:
            raise DataError(path, f"line {n}: ids are >= 0 and colours 0..255")
        rows[k] = (parts[1].strip(), rgb)
    rows.pop(0, None)  # 0 is always unlabelled
    if sorted(rows) != list(range(1, len(rows) + 1)) or not rows:
        raise DataError(path, f"class ids must run 1..K-1 without gaps, found {sorted(rows)[:10]}")
    return with_unlabelled(f"file:{path.name}", [rows[k][0] for k in sorted(rows)], [rows[k][1] for k in sorted(rows)])


def class_set(name: str = "scannet20", path: str | Path | None = None) -> ClassSet:
    """A built-in set by name, or name=file with the TSV at path."""
    if name == "file":
        if not path:
            raise ConfigError("classes=file needs classes.path=FILE (a TSV of id, name, r, g, b)")
        return read_class_tsv(path)
    if name not in BUILT_IN:
        raise ConfigError(f"unknown class set {name!r}; known: {', '.join(BUILT_IN)}, file")
    return BUILT_IN[name]


def num_classes_of(name: str, path: str | None = None) -> int:
    """The number of class ids (unlabelled included) of a set: the config's num_classes."""
    return class_set(name, path).num_classes


MAPPINGS = {("nyu40", "scannet20"): lambda: torch.from_numpy(nyu40_to_class_lut(41))}


def recorded_class_set(record: dict | None, num_classes: int) -> ClassSet:
    """The class set a checkpoint records (checkpoints from before class sets hold scannet20's 21 classes)."""
    if not record:
        if num_classes != SCANNET20.num_classes:
            raise ValueError(f"a model of {num_classes} classes that records no class set (checkpoints without one "
                             f"hold ScanNet's {SCANNET20.num_classes})")
        return SCANNET20
    known = BUILT_IN.get(record["name"])
    if known is not None and list(known.names) == list(record["names"]):
        return known
    palette = np.asarray(record.get("palette") or spread_palette(len(record["names"])), dtype=np.uint8)
    return ClassSet(str(record["name"]), tuple(record["names"]), palette)


def mapping(source: str, target: str) -> torch.Tensor | None:
    """(K_source,) int64 lookup from the class ids of `source` to those of `target` (0 where none), None if the sets
    are the same; ConfigError when no mapping between them is known."""
    if source == target:
        return None
    if (source, target) not in MAPPINGS:
        known = ", ".join(f"{a} -> {b}" for a, b in MAPPINGS)
        raise ConfigError(f"the checkpoint predicts the {source} classes but the data is labelled in {target}; "
                          f"no mapping between them is known (known: {known})")
    return MAPPINGS[(source, target)]()


def mapped_ids(ids: torch.Tensor, lut: torch.Tensor | None) -> torch.Tensor:
    """Class ids of one set in another's through lut (from mapping); unchanged when lut is None (the same set)."""
    return ids if lut is None else lut[ids]


def configured_class_set(cfg) -> ClassSet:
    """The class set a run's config names (classes=..., scannet20 when the config has no classes group)."""
    node = cfg.get("classes") if cfg is not None else None
    return SCANNET20 if node is None else class_set(str(node.name), node.get("path"))


def check_data_classes(dataset, classes: ClassSet, data_name: str, what: str) -> None:
    """Refuse data labelled in another class set than the one the run works in (datasets name the classes= they
    were given: a user's file is "file")."""
    have = getattr(dataset, "classes", SCANNET20.name)
    if have != classes.kind:
        raise ConfigError(f"classes={classes.name}: data={data_name} is labelled in {have}, so {what} of "
                          f"{classes.name} cannot be scored against it")


__all__ = ["ADE20K", "BUILT_IN", "ClassSet", "NYU40", "SCANNET20", "check_data_classes", "class_set",
           "configured_class_set", "mapped_ids", "mapping", "num_classes_of", "read_class_tsv", "recorded_class_set"]
