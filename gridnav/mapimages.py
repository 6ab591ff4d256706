"""Map images and ROS map_server maps: the pixels of a PGM or PNG image, the keys of a map_server
YAML file, and the occupancy map_server gives each pixel in its three modes.

Images are read whole through :mod:`gridnav.reading` (a regular file, at most
:data:`IMAGE_MAX_BYTES`), their size checked against :data:`MAX_SIDE` and :data:`MAX_CELLS`
from the header before any pixel is decoded. PGM (``P5`` binary and ``P2`` plain, any maxval
up to 65535) is parsed here, its samples kept with their maxval; PNG goes through Pillow, 8-bit
samples over 255 and 16-bit grey over 65535. A grey level is always taken as a fraction of
its image's maxval, so a 16-bit image is read at its full depth, never clipped to 8 bits.

The ROS modes are those of ROS 2's ``nav2_map_server`` (``map_io.cpp``), with ``shade`` the mean
of a pixel's colour channels (a grey pixel: its level) over the maxval and ``occ = 1 - shade``
(``shade`` with ``negate: 1``):

- ``trinary``: occupied (100) where ``occ > occupied_thresh``, free (0) where
  ``occ < free_thresh``, unknown (-1) in between; an alpha channel is averaged in with the
  colour channels;
- ``scale``: as trinary, but a pixel in between keeps ``rint(100 (occ - free) / (occupied -
  free))`` (0 to 100), and a pixel not fully opaque is unknown;
- ``raw``: the grey level ``round(255 shade)`` is the occupancy itself: 0 to 100 as they are,
  above 100 unknown; thresholds and ``negate`` are not applied. ROS 1's map_server negates raw
  pixels, ROS 2's does not, so a raw map with ``negate: 1`` is refused.

gridnav's grid is boolean: a cell is blocked where map_server gives 100 (occupied), as the ROS
costmap's static layer reads a map with its default ``lethal_cost_threshold`` of 100, and
unknown cells are blocked unless ``unknown_blocked=False``; every other value (scale's 1 to 99,
raw's 0 to 99) is free.
"""

from __future__ import annotations

import io
import math
import re
import struct
from numbers import Real
from pathlib import Path

import numpy as np
import yaml

from .errors import MapError
from .reading import read_bytes

MAX_SIDE = 8192
"""The longest side a map may have, in cells."""
MAX_CELLS = 2**26
"""The most cells a map may have (64 Mi: a 8192 x 8192 map)."""
IMAGE_MAX_BYTES = 2**28
"""The largest image file read (256 MiB: a 8192 x 8192 16-bit PGM is 128 MiB)."""
YAML_MAX_BYTES = 2**20
"""The largest map_server YAML file read (1 MiB)."""
MODES = ("trinary", "scale", "raw")
"""The map_server modes (the YAML's ``mode``; ``trinary`` when it has none)."""
_PNG = b"\x89PNG\r\n\x1a\n"
_PGM_NUMBER = re.compile(rb"(?:\s|#[^\n]*\n?)*([0-9]{1,10})")  # whitespace and comments, then a number


def bad(path, why: str) -> MapError:
    """The MapError ``map: '{path}' {why}``."""
    return MapError(f"map: {str(path)!r} {why}")


def check_size(path, h: int, w: int) -> None:
    """MapError unless an ``h`` x ``w`` map fits :data:`MAX_SIDE` and :data:`MAX_CELLS`."""
    if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE) or h * w > MAX_CELLS:
        raise bad(path, f"is {w} x {h} cells; gridnav reads maps of 1 to {MAX_SIDE} cells a side, "
                        f"at most {MAX_CELLS} cells")


# ----------------------------------------------------------------------------- pixels

def _pgm_header(data: bytes, p: Path) -> tuple[int, int, int, int]:
    """(width, height, maxval, offset of the raster) of a PGM; comments (``#`` to the line's
    end) allowed between the header's numbers."""
    pos, values = 2, []
    while len(values) < 3:
        m = _PGM_NUMBER.match(data, pos)
        if m is None:
            raise bad(p, "is a PGM image with a bad header (width, height, maxval)")
        values.append(int(m.group(1)))
        pos = m.end()
    if pos >= len(data) or data[pos:pos + 1] not in b" \t\r\n\x0b\x0c":
        raise bad(p, "is a PGM image with a bad header (width, height, maxval)")
    w, h, maxval = values
    check_size(p, h, w)
    if not 1 <= maxval <= 65535:
        raise bad(p, f"is a PGM image of maxval {maxval}; PGM's maxval is 1 to 65535")
    return w, h, maxval, pos + 1


def _plain_samples(raw: np.ndarray, n: int, p: Path) -> np.ndarray:
    """The first ``n`` decimal numbers of a plain PGM's raster (bytes as uint8)."""
    digit = (raw >= 48) & (raw <= 57)
    if not (digit | np.isin(raw, (9, 10, 11, 12, 13, 32))).all():
        raise bad(p, "is a plain PGM image with a sample that is not a decimal number")
    edge = np.diff(digit.astype(np.int8), prepend=0, append=0)
    starts, ends = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)
    if len(starts) < n:
        raise bad(p, f"is a PGM image with {len(starts)} of its {n} samples (truncated?)")
    starts, lengths = starts[:n], (ends - starts)[:n]
    if lengths.max(initial=0) > 5:
        raise bad(p, "is a PGM image with a sample above its maxval")
    values = np.zeros(n, dtype=np.int64)
    for k in range(int(lengths.max(initial=0))):
        sel = lengths > k
        values[sel] = values[sel] * 10 + (raw[starts[sel] + k] - 48)
    return values


def _pgm(data: bytes, p: Path) -> tuple[np.ndarray, int]:
    w, h, maxval, at = _pgm_header(data, p)
    n = w * h
    if data[:2] == b"P5":
        width = 1 if maxval < 256 else 2
        if len(data) - at < n * width:
            raise bad(p, f"is a PGM image with {(len(data) - at) // width} of its {n} samples (truncated?)")
        samples = np.frombuffer(data, dtype=np.uint8 if width == 1 else ">u2", count=n, offset=at)
    else:
        samples = _plain_samples(np.frombuffer(data, np.uint8)[at:], n, p)
    if samples.max(initial=0) > maxval:
        raise bad(p, f"is a PGM image with a sample above its maxval {maxval}")
    return samples.reshape(h, w, 1), maxval


def _png(data: bytes, p: Path, channels: str) -> tuple[np.ndarray, int]:
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise bad(p, "is not a readable PNG or PGM image (a PNG without its header)")
    w, h = struct.unpack(">II", data[16:24])
    check_size(p, h, w)  # before Pillow decodes a pixel
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data), formats=["PNG"]) as img:
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                samples, maxval = np.asarray(img).astype(np.int64), 65535
                if samples.min(initial=0) < 0 or samples.max(initial=0) > maxval:
                    raise bad(p, "is a PNG image with samples outside 0..65535")
                return samples.reshape(samples.shape[0], samples.shape[1], 1), maxval
            if channels == "grey" or img.mode == "1":
                img = img.convert("L")
            elif img.mode in ("P", "PA"):
                img = img.convert("RGBA" if img.mode == "PA" or "transparency" in img.info else "RGB")
            elif img.mode not in ("L", "LA", "RGB", "RGBA"):
                raise bad(p, f"is a PNG image of mode {img.mode!r}; gridnav reads grey, grey-alpha, RGB and RGBA")
            samples = np.asarray(img)
            samples = samples.reshape(samples.shape[0], samples.shape[1], -1)
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        if isinstance(exc, MapError):
            raise
        raise bad(p, f"is not a readable PNG or PGM image ({type(exc).__name__})") from None
    return samples, 255


def read_pixels(p: Path, channels: str = "grey") -> tuple[np.ndarray, int]:
    """(rows, columns, k) integer samples of the PGM or PNG image ``p`` (row 0 at the top), and
    their maxval; the format is told by the file's first bytes. ``channels="grey"``: k = 1, a PNG
    in colour converted as Pillow's ``L`` (ITU-R 601 luma); ``"rgba"``: a PNG's own channels
    (grey, grey-alpha, RGB, RGBA: k = 1 to 4). MapError for anything else."""
    data = read_bytes(p, "map", MapError, IMAGE_MAX_BYTES)
    if data[:2] in (b"P5", b"P2"):
        return _pgm(data, p)
    if data[:8] == _PNG:
        return _png(data, p, channels)
    raise bad(p, "is not a readable PNG or PGM image")


# ----------------------------------------------------------------------------- map_server

class _NoAliases(yaml.SafeLoader):
    """PyYAML's safe loader refusing aliases (``*name``), so an alias bomb is never expanded."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            raise yaml.composer.ComposerError(None, None, "it holds an alias (*name)", self.peek_event().start_mark)
        return super().compose_node(parent, index)


def _yaml_doc(p: Path):
    """The parsed YAML of ``p`` (at most :data:`YAML_MAX_BYTES`, no aliases)."""
    raw = read_bytes(p, "map", MapError, YAML_MAX_BYTES)
    try:
        return yaml.load(raw, Loader=_NoAliases)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise bad(p, f"is not YAML{where} ({getattr(exc, 'problem', None) or type(exc).__name__})") from None
    except (ValueError, RecursionError) as exc:  # an integer of too many digits, too deep a nesting
        raise bad(p, f"is not a YAML map file ({type(exc).__name__})") from None


def _real(value) -> float | None:
    """A YAML number as a float (a string such as ``5e-2``, which YAML 1.1 leaves a string, too); None if it is none."""
    number = isinstance(value, Real) and not isinstance(value, bool)
    if number or (isinstance(value, str) and re.fullmatch(r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*", value)):
        try:
            return float(value)
        except OverflowError:  # an integer beyond float's range
            return math.inf
    return None


def _number(p: Path, doc: dict, key: str, default, lo: float, hi: float, lo_open: bool = False) -> float:
    if key not in doc:
        if default is None:
            raise bad(p, f"has no {key!r}")
        return default
    v = _real(doc[key])
    if v is None or not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        where = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if math.isinf(hi) else ']'}"
        raise bad(p, f"{key!r} is {_brief(doc[key])}, not a finite number in {where}")
    return v


def _brief(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def ros_fields(p: Path) -> dict:
    """The map_server keys of the YAML file ``p``, typed and ranged: ``image`` (a non-empty
    string), ``resolution`` (> 0), ``origin`` (3 finite numbers; [0, 0, 0] if absent), ``negate``
    (0 or 1, or a YAML boolean), ``occupied_thresh`` and ``free_thresh`` (in [0, 1], free below
    occupied; 0.65 and 0.196 if absent), ``mode`` (:data:`MODES`). Other keys are ignored, as
    map_server ignores them. MapError naming the key otherwise."""
    doc = _yaml_doc(p)
    if not isinstance(doc, dict):
        raise bad(p, "is not a YAML mapping of map_server keys (image, resolution, origin, ...)")
    image = doc.get("image")
    if not isinstance(image, str) or not image.strip():
        raise bad(p, "has no 'image'" if image is None else f"'image' is {_brief(image)}, not a file name")
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    xyz = [_real(v) for v in origin] if isinstance(origin, list) else []
    if len(xyz) != 3 or not all(v is not None and math.isfinite(v) for v in xyz):
        raise bad(p, f"'origin' is {_brief(origin)}, not [x, y, yaw] (3 finite numbers)")
    negate = doc.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise bad(p, f"'negate' is {_brief(negate)}, not 0 or 1")
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise bad(p, f"'mode' is {_brief(mode)}, not one of {', '.join(MODES)}")
    out = {"image": image, "origin": tuple(xyz), "negate": bool(negate), "mode": mode,
           "resolution": _number(p, doc, "resolution", None, 0.0, math.inf, lo_open=True),
           "occupied_thresh": _number(p, doc, "occupied_thresh", 0.65, 0.0, 1.0),
           "free_thresh": _number(p, doc, "free_thresh", 0.196, 0.0, 1.0)}
    if not out["free_thresh"] < out["occupied_thresh"]:
        raise bad(p, f"'free_thresh' {out['free_thresh']:g} is not below 'occupied_thresh' {out['occupied_thresh']:g}")
    if mode == "raw" and out["negate"]:
        raise bad(p, "has mode raw with negate 1, which ROS 1 (negated) and ROS 2 (not) read differently")
    return out


def image_path(p: Path, image: str) -> Path:
    """The image a map YAML at ``p`` names: an absolute path as it is, else beside the YAML."""
    return Path(image) if Path(image).is_absolute() else p.parent / image


def occupancy_values(samples: np.ndarray, maxval: int, fields: dict) -> np.ndarray:
    """(rows, columns) int8: what map_server's mode ``fields['mode']`` gives each pixel of
    ``samples`` (:func:`read_pixels` with ``channels="rgba"``): 100 occupied, 0 free, -1
    unknown, scale's 1 to 99 (the module's docstring)."""
    k = samples.shape[2]
    colour = samples[..., :3] if k >= 3 else samples[..., :1]
    alpha = samples[..., k - 1] if k in (2, 4) else None
    mode, occ_t, free_t = fields["mode"], fields["occupied_thresh"], fields["free_thresh"]
    if mode == "trinary" and alpha is not None:  # alpha averaged in: R, G, B (a grey level thrice) and alpha
        shade = (colour.sum(axis=2) * (3 // colour.shape[2]) + alpha) / (4.0 * maxval)
    else:
        shade = colour.mean(axis=2) / maxval
    if mode == "raw":
        level = np.floor(shade * 255.0 + 0.5)  # std::round: halves away from zero
        return np.where(level <= 100, level, -1).astype(np.int8)
    occ = shade if fields["negate"] else 1.0 - shade
    out = np.full(shade.shape, -1, dtype=np.int8)
    if mode == "scale":
        between = np.rint((occ - free_t) / (occ_t - free_t) * 100.0)
        out = np.clip(between, 0, 100).astype(np.int8)
        if alpha is not None:
            out[alpha != maxval] = -1
            out[(occ > occ_t) & (alpha == maxval)] = 100
            out[(occ < free_t) & (alpha == maxval)] = 0
            return out
    out[occ > occ_t] = 100
    out[occ < free_t] = 0
    return out
