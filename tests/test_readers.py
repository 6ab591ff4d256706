"""The bounded reader (gridnav.reading) and the map and dataset formats read through it: regular
files only (a FIFO refused without blocking, /dev/zero refused, not read), byte and line caps,
the 10^7-comma CSV, 16-bit images, the ROS map_server modes checked pixel by pixel against
map_server's own rules, YAML as map_server reads it, MovingAI files with their citation blocks,
precision-aware reference lengths, and strict arguments."""

from __future__ import annotations

import math
import os
import re
import resource
import shutil
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gridnav.errors import ConfigError, DatasetError, MapError
from gridnav.expert import astar_with_cost
from gridnav.maps import GridMap, MapSampler, draw_world, load_map, load_scenarios, occupancy_sha256
from gridnav.reading import LineCaps, read_bytes, read_text

ROOT = Path(__file__).resolve().parents[1]
MOVINGAI = ROOT / "tests" / "data" / "movingai"
CITATION = textwrap.dedent("""\

    ///////////////////////////////////////////////////////////////
      article{sturtevant2012benchmarks,
      title={Benchmarks for Grid-Based Pathfinding},
      author={Sturtevant, N.},
      year={2012},
    }
    ///////////////////////////////////////////////////////////////
    """)


def _child(code: str, limit_bytes: int | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh Python (address space capped at ``limit_bytes``), so a reader
    that blocks or grows fails this test instead of hanging or exhausting the machine."""
    def cap():
        if limit_bytes is not None:
            resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=timeout,
                          preexec_fn=cap, env={**os.environ, "PYTHONPATH": str(ROOT)})


# ----------------------------------------------------------------------------- regular files only

def test_a_fifo_is_refused_by_every_reader_without_blocking(tmp_path):
    """Opening a FIFO for reading blocks until a writer comes; every reader refuses one before."""
    for name in ("p.scen", "p.map", "p.yaml", "p.pgm", "p.txt", "p.csv", "p.json"):
        os.mkfifo(tmp_path / name)
    code = textwrap.dedent(f"""
        from pathlib import Path
        from gridnav.errors import GridnavError, ModelFileError
        from gridnav.maps import load_map, load_scenarios
        from gridnav.dataset import load_dataset
        from gridnav.files import read_json
        d = Path({str(tmp_path)!r})
        for f, name in [(load_scenarios, "p.scen"), (load_map, "p.map"), (load_map, "p.yaml"), (load_map, "p.pgm"),
                        (load_map, "p.txt"), (load_dataset, "p.csv"),
                        (lambda p: read_json(p, ModelFileError, "manifest", "model"), "p.json")]:
            try:
                f(d / name)
                print("read", name)
            except GridnavError as e:
                print(e)
    """)
    r = _child(code, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 7, r.stdout
    for line, name in zip(lines, ("p.scen", "p.map", "p.yaml", "p.pgm", "p.txt", "p.csv", "p.json")):
        assert name in line and ("FIFO" in line or "not a regular file" in line), line


def test_evaluate_refuses_dev_zero_and_a_fifo_as_its_scenarios(tmp_path):
    """`gridnav evaluate --map M --scen /dev/zero` read the device until memory ran out; the
    size cap read st_size, which is 0 for a device. Under a 1 GiB address-space cap it is now a
    one-line refusal, and a FIFO as --scen is refused instead of blocking for ever."""
    os.mkfifo(tmp_path / "pipe.scen")
    for scen, words in (("/dev/zero", "character device"), (str(tmp_path / "pipe.scen"), "FIFO")):
        code = ("import sys; from gridnav.app.cli import main; sys.exit(main(['evaluate', '--policy', 'expert', "
                f"'--map', {str(MOVINGAI / 'arena.map')!r}, '--scen', {scen!r}]))")
        r = _child(code, limit_bytes=2**30, timeout=120)
        assert r.returncode == 2, r.stderr
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith("gridnav: error: ") and words in last and scen in last, r.stderr
        assert "Traceback" not in r.stderr


def test_devices_folders_sockets_and_missing_files_are_refused_by_the_reader(tmp_path):
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s.map"))
        for path, words in ((Path("/dev/zero"), "character device"), (tmp_path, "folder"),
                            (tmp_path / "s.map", "socket"), (tmp_path / "none.map", "no such file")):
            with pytest.raises(MapError, match=words) as e:
                read_bytes(path, "map", MapError, 1024)
            assert str(e.value).startswith(f"map: {str(path)!r} ")
            with pytest.raises(MapError, match=words):
                load_map(path)
    finally:
        sock.close()


def test_the_byte_cap_is_counted_while_reading_and_lines_are_capped(tmp_path):
    p = tmp_path / "f.txt"
    p.write_bytes(b"x" * 1000)
    assert read_bytes(p, "map", MapError, 1000) == b"x" * 1000
    with pytest.raises(MapError, match="larger than 999 bytes"):
        read_bytes(p, "map", MapError, 999)
    p.write_bytes(b"ab\n" * 5 + b"abcdef\nab")
    assert read_text(p, "map", MapError, 100, max_lines=7, max_line_bytes=6).endswith("abcdef\nab")
    with pytest.raises(MapError, match="more than 6 lines"):
        read_text(p, "map", MapError, 100, max_lines=6)
    with pytest.raises(MapError, match="line 6 is longer than 5 bytes"):
        read_text(p, "map", MapError, 100, max_line_bytes=5)
    p.write_bytes("\ufeffé\n".encode() + b"\xff\n")
    with pytest.raises(MapError, match="not UTF-8 text .byte 6 is 0xff"):
        read_text(p, "map", MapError, 100)
    p.write_bytes("\ufeffé\n".encode())
    assert read_text(p, "map", MapError, 100) == "é\n"  # the byte order mark dropped


def test_line_caps_agree_with_a_line_by_line_count_for_any_chunking():
    """LineCaps sees a file in arbitrary chunks; its verdict (the first line breaking a cap, or
    none) is that of counting each whole line, for every split of the same bytes."""
    class Refused(Exception):
        pass

    def whole_lines(data, max_line_bytes, max_fields):
        header, lines = None, data.split(b"\n")
        for n, line in enumerate(lines if lines[-1] else lines[:-1], 1):  # a final line end ends no new line
            cap = max_fields if header is None else min(header, max_fields)
            if len(line) > max_line_bytes or line.count(b",") + 1 > cap:
                return n
            header = line.count(b",") + 1 if header is None else header
        return None

    def chunked(data, max_line_bytes, max_fields, cuts):
        caps = LineCaps(Refused, max_line_bytes=max_line_bytes, sep=b",", max_fields=max_fields)
        try:
            for a, b in zip([0, *cuts], [*cuts, len(data)]):
                caps.feed(data[a:b])
        except Refused as exc:
            return int(str(exc).split()[1])
        return None

    rng = np.random.default_rng(7)
    for _ in range(3000):
        data = bytes(rng.choice(list(b"ab,\n"), size=int(rng.integers(0, 30))).astype(np.uint8))
        mlb, mf = int(rng.integers(1, 9)), int(rng.integers(1, 6))
        cuts = sorted(rng.choice(np.arange(1, max(len(data), 2)), size=min(3, max(len(data) - 1, 0)), replace=False))
        assert chunked(data, mlb, mf, list(cuts)) == whole_lines(data, mlb, mf), (data, mlb, mf, cuts)


# ----------------------------------------------------------------------------- CSV datasets

def test_a_csv_with_ten_million_commas_is_refused_at_its_line_by_the_real_cli(tmp_path):
    """A header, a row, then 10^7 commas on that row: pandas grew past 4 GB on it. Run by the
    real `gridnav info` under a 1 GiB address-space cap: refused in one line naming line 2."""
    from gridnav.dataset import columns

    path = tmp_path / "commas.csv"
    path.write_text(",".join(columns(8)) + "\n" + ",".join(["0"] * len(columns(8))) + "," * 10**7 + "\n")
    code = f"import sys; from gridnav.app.cli import main; sys.exit(main(['info', {str(path)!r}]))"
    r = _child(code, limit_bytes=2**30)
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert r.stderr.splitlines() == [f"gridnav: error: data: {str(path)!r} line 2 has more than 16 fields "
                                     "(the header has 16)"]


def test_a_csv_header_wider_than_any_dataset_is_refused(tmp_path):
    from gridnav.dataset import load_dataset

    path = tmp_path / "wide.csv"
    path.write_text(",".join(f"c{i}" for i in range(41)) + "\n")
    with pytest.raises(DatasetError, match="line 1 has more than 40 fields"):
        load_dataset(path)


# ----------------------------------------------------------------------------- 16-bit images

def _pgm(path: Path, levels: np.ndarray, maxval: int, plain: bool = False) -> Path:
    h, w = levels.shape
    head = f"P{2 if plain else 5}\n# written by the tests\n{w} {h}\n{maxval}\n".encode()
    body = (" ".join(map(str, levels.ravel())) + "\n").encode() if plain else \
        levels.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    path.write_bytes(head + body)
    return path


def test_sixteen_bit_images_are_read_at_their_depth(tmp_path):
    """Dark is blocked below threshold x maxval. A 16-bit image was clipped to 255, so every
    level above 255 read as white and 4 of these 5 dark cells as free."""
    levels = np.array([[0, 300, 5000, 20000, 32000, 40000, 65535]])
    want = levels < 0.5 * 65535
    p16 = tmp_path / "p16.png"
    Image.fromarray(levels.astype(np.uint16)).save(p16)
    assert Image.open(p16).mode in ("I;16", "I")
    np.testing.assert_array_equal(load_map(p16).occupancy[::-1], want)
    np.testing.assert_array_equal(load_map(_pgm(tmp_path / "p16.pgm", levels, 65535)).occupancy[::-1], want)
    np.testing.assert_array_equal(load_map(_pgm(tmp_path / "plain.pgm", levels, 65535, plain=True)).occupancy[::-1],
                                  want)
    odd = np.array([[0, 100, 499, 500, 501, 1000]])  # maxval 1000: blocked below 500
    for plain in (False, True):
        got = load_map(_pgm(tmp_path / f"m{plain}.pgm", odd, 1000, plain), threshold=0.5).occupancy[::-1]
        np.testing.assert_array_equal(got, [[True, True, True, False, False, False]])
    np.testing.assert_array_equal(load_map(_pgm(tmp_path / "m8.pgm", np.array([[0, 127, 128, 255]]), 255))
                                  .occupancy[::-1], [[True, True, False, False]])


@pytest.mark.parametrize("data, words", [
    (b"P5\n2 1\n65535\n\x00\x00", "1 of its 2 samples"),
    (b"P5\n2 1\n1000\n\x03\xe9\x00\x00", "above its maxval 1000"),
    (b"P5\n2 1\n70000\n\x00\x00", "maxval 70000"),
    (b"P5\n2\n", "bad header"),
    (b"P2\n2 1\n255\n1 x\n", "not a decimal number"),
    (b"P5\n9000 9000\n255\n", "9000 x 9000"),
])
def test_a_bad_pgm_is_one_line(tmp_path, data, words):
    (tmp_path / "b.pgm").write_bytes(data)
    with pytest.raises(MapError, match=words) as e:
        load_map(tmp_path / "b.pgm")
    assert "b.pgm" in str(e.value) and "\n" not in str(e.value)


def test_a_png_too_large_is_refused_from_its_header(tmp_path):
    """The size is read from the PNG's IHDR before Pillow decodes anything."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", 20000, 20000, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    (tmp_path / "big.png").write_bytes(b"\x89PNG\r\n\x1a\n" + chunk)
    with pytest.raises(MapError, match="20000 x 20000 cells"):
        load_map(tmp_path / "big.png")


# ----------------------------------------------------------------------------- ROS map_server

def _map_server(pixel: tuple, maxval: int, mode: str, negate: bool, occupied: float, free: float) -> int:
    """nav2_map_server's value (map_io.cpp, loadMapFromFile) for one pixel: (grey,), (grey,
    alpha), (r, g, b) or (r, g, b, alpha), written out pixel by pixel as map_server does it."""
    colour = list(pixel[:3]) if len(pixel) >= 3 else [pixel[0]] * 3
    alpha = pixel[-1] if len(pixel) in (2, 4) else None
    channels = colour + ([alpha] if mode == "trinary" and alpha is not None else [])
    shade = (sum(channels) / len(channels)) / maxval
    occ = shade if negate else 1.0 - shade
    if mode == "trinary":
        return 100 if occupied < occ else (0 if occ < free else -1)
    if mode == "scale":
        if alpha is not None and alpha != maxval:
            return -1
        if occupied < occ:
            return 100
        return 0 if occ < free else int(round((occ - free) / (occupied - free) * 100.0))
    level = math.floor(shade * 255 + 0.5)
    return level if 0 <= level <= 100 else -1


def _ros(tmp_path: Path, pixels: np.ndarray, yaml: str, name: str = "m") -> Path:
    Image.fromarray(pixels).save(tmp_path / f"{name}.png")
    (tmp_path / f"{name}.yaml").write_text(f"image: {name}.png\nresolution: 0.05\n" + yaml)
    return tmp_path / f"{name}.yaml"


@pytest.mark.parametrize("mode, negate", [("trinary", 0), ("trinary", 1), ("scale", 0), ("scale", 1), ("raw", 0)])
@pytest.mark.parametrize("channels", ["L", "LA", "RGB", "RGBA"])
def test_ros_modes_cell_by_cell_as_map_server_gives_them(tmp_path, mode, negate, channels):
    """Every pixel of a 16 x 16 image of random levels (and the thresholds' own levels) gets
    map_server's value; gridnav blocks the 100s and, by default, the unknowns (-1)."""
    rng = np.random.default_rng(3)
    k = len(channels)
    px = rng.integers(0, 256, size=(16, 16, k)).astype(np.uint8)
    px[0, :8, :] = np.array([0, 50, 99, 100, 101, 102, 200, 255], dtype=np.uint8)[:, None]  # raw's edges
    px[1, :4, :] = np.array([89, 90, 102, 205], dtype=np.uint8)[:, None]  # about the thresholds 0.6 and 0.196
    if k in (2, 4):
        px[..., -1] = np.where(rng.random((16, 16)) < 0.7, 255, px[..., -1])  # most pixels opaque
    img = px[..., 0] if k == 1 else px
    yaml = f"origin: [0, 0, 0]\nnegate: {negate}\noccupied_thresh: 0.6\nfree_thresh: 0.196\nmode: {mode}\n"
    path = _ros(tmp_path, img, yaml)
    want = np.array([[_map_server(tuple(int(v) for v in px[r, c]), 255, mode, bool(negate), 0.6, 0.196)
                      for c in range(16)] for r in range(16)])
    values = set(want.ravel().tolist())
    assert 100 in values and (-1 in values) == (mode != "scale" or k in (2, 4))
    assert mode != "scale" or len(values - {-1, 0, 100}) > 5  # scale's levels in between
    np.testing.assert_array_equal(load_map(path).occupancy[::-1], (want == 100) | (want == -1))
    np.testing.assert_array_equal(load_map(path, unknown_blocked=False).occupancy[::-1], want == 100)


def test_a_raw_map_is_not_read_inverted(tmp_path):
    """Raw: the level is the occupancy (0 free ... 100 occupied, above 100 unknown). It was read
    with the trinary thresholds, which made 0 occupied and 255 free."""
    levels = np.array([[0, 30, 99, 100, 101, 255]], dtype=np.uint8)
    path = _ros(tmp_path, levels, "mode: raw\n")
    np.testing.assert_array_equal(load_map(path, unknown_blocked=False).occupancy[::-1],
                                  [[False, False, False, True, False, False]])
    np.testing.assert_array_equal(load_map(path).occupancy[::-1], [[False, False, False, True, True, True]])
    (tmp_path / "n.yaml").write_text("image: m.png\nresolution: 0.05\nmode: raw\nnegate: 1\n")
    with pytest.raises(MapError, match="raw with negate 1"):
        load_map(tmp_path / "n.yaml")


def test_a_sixteen_bit_ros_map(tmp_path):
    """The gridnav world of a 16-bit PGM map: 5 dark cells, all blocked (1 of 5 was)."""
    levels = np.array([[0, 1000, 8000, 15000, 22000, 65535, 65535]])
    _pgm(tmp_path / "p16.pgm", levels, 65535)
    (tmp_path / "p16.yaml").write_text("image: p16.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    m = load_map(tmp_path / "p16.yaml")
    np.testing.assert_array_equal(m.occupancy[::-1], [[True] * 5 + [False] * 2])


@pytest.mark.parametrize("yaml", [
    "{image: 'm.png', resolution: 0.05, origin: [-1.0, -2.0, 0.0], negate: 0, occupied_thresh: 0.65, free_thresh: 0.196}\n",
    "\ufeffimage: m.png\nresolution: 0.05\norigin: [-1.0, -2.0, 0.0]\n",
    "image: m.png  # the map\nresolution: 5e-2\norigin:\n  - -1.0\n  - -2.0\n  - 0\nnegate: false\nextra_key: [1, 2]\n",
])
def test_map_yaml_as_map_server_reads_it(tmp_path, yaml):
    """Flow style, a byte order mark, comments, a block list, 5e-2 (a string to YAML 1.1) and
    keys map_server does not know: the same map."""
    Image.fromarray(np.array([[0, 254], [254, 0]], dtype=np.uint8)).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_bytes(yaml.encode("utf-8"))
    m = load_map(tmp_path / "m.yaml")
    assert (m.resolution, m.origin) == (0.05, (-1.0, -2.0, 0.0))
    np.testing.assert_array_equal(m.occupancy[::-1], [[True, False], [False, True]])


def test_a_quoted_image_name_keeps_its_hash(tmp_path):
    Image.fromarray(np.array([[0, 254]], dtype=np.uint8)).save(tmp_path / "o#k.png")
    (tmp_path / "m.yaml").write_text('image: "o#k.png"\nresolution: 0.1\n')
    from gridnav.maps import ros_image

    assert load_map(tmp_path / "m.yaml").width == 2
    assert ros_image(tmp_path / "m.yaml") == tmp_path / "o#k.png"
    assert ros_image(tmp_path / "o#k.png") is None


@pytest.mark.parametrize("yaml, words", [
    ("resolution: 0.05\n", "has no 'image'"),
    ("image: m.png\nresolution: 0\n", "'resolution' is 0"),
    ("image: m.png\nresolution: .nan\n", "'resolution' is nan"),
    ("image: m.png\nresolution: -0.05\n", "'resolution'"),
    ("image: m.png\n", "has no 'resolution'"),
    ("image: m.png\nresolution: 0.05\norigin: [0, 0]\n", "'origin'"),
    ("image: m.png\nresolution: 0.05\norigin: [0, .inf, 0]\n", "'origin'"),
    ("image: m.png\nresolution: 0.05\nnegate: 2\n", "'negate' is 2"),
    ("image: m.png\nresolution: 0.05\nfree_thresh: 0.7\n", "'free_thresh' 0.7 is not below"),
    ("image: m.png\nresolution: 0.05\noccupied_thresh: 1.5\n", "'occupied_thresh' is 1.5"),
    ("image: m.png\nresolution: 0.05\nmode: binary\n", "'mode' is 'binary'"),
    ("image: [m.png]\nresolution: 0.05\n", "'image' is ['m.png']"),
    ("- image\n- m.png\n", "not a YAML mapping"),
    ("image: m.png\nresolution: 0.05\n  bad: indent\n", "not YAML at line 3"),
    ("a: &a [1, 1]\nb: &b [*a, *a]\nc: [*b, *b]\nimage: m.png\nresolution: 0.05\n", "alias"),
    ("image: m.png\nresolution: 0.05\n" + "# pad\n" * 200_000, "larger than 1048576 bytes"),
])
def test_a_bad_map_yaml_is_one_line_naming_the_key(tmp_path, yaml, words):
    Image.fromarray(np.array([[0, 254]], dtype=np.uint8)).save(tmp_path / "m.png")
    (tmp_path / "bad.yaml").write_text(yaml)
    with pytest.raises(MapError, match=re.escape(words)) as e:
        load_map(tmp_path / "bad.yaml")
    assert "bad.yaml" in str(e.value) and "\n" not in str(e.value)


# ----------------------------------------------------------------------------- MovingAI files as people have them

def test_a_movingai_map_and_scenarios_with_a_citation_block(tmp_path):
    """Copies of the benchmark files often end in a citation block; the map is its 49 rows and
    the scenarios are the 130 lines before the block, each with a note saying what was ignored."""
    (tmp_path / "arena.map").write_text((MOVINGAI / "arena.map").read_text() + CITATION)
    (tmp_path / "arena.map.scen").write_text((MOVINGAI / "arena.map.scen").read_text() + CITATION)
    m, clean = load_map(tmp_path / "arena.map"), load_map(MOVINGAI / "arena.map")
    np.testing.assert_array_equal(m.occupancy, clean.occupancy)
    assert clean.notes == () and len(m.notes) == 1
    assert "arena.map" in m.notes[0] and "after its 49 map rows, from line 55" in m.notes[0] and "ignored" in m.notes[0]
    scens = load_scenarios(tmp_path / "arena.map.scen")
    assert scens == load_scenarios(MOVINGAI / "arena.map.scen") and len(scens) == 130
    assert len(scens.notes) == 1 and "after its last scenario, from line 133" in scens.notes[0]
    assert load_scenarios(MOVINGAI / "arena.map.scen").notes == ()


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.rsplit("\n", 3)[0] + "\n", "has 47 map rows, its header says 49 (truncated?)"),
    (lambda t: t.rsplit("\n", 3)[0] + "\n\n\n" + CITATION, "has 47 map rows, its header says 49"),
    (lambda t: t.replace("TTT............TTTT.TTT", "TTT............TTTT.TT", 1), "row 2 has 48 cells, the header says 49"),
    (lambda t: t.replace("TTT............TTTT.TTT", "TTT.....#......TTTT.TTT", 1), "row 2, column 9 holds '#'"),
    (lambda t: t.replace("TTT............TTTT.TTT", "TTT.....é......TTTT.TTT", 1), "row 2, column 9 holds 'é'"),
])
def test_a_bad_movingai_map_says_what_is_wrong(tmp_path, edit, words):
    (tmp_path / "a.map").write_text(edit((MOVINGAI / "arena.map").read_text()))
    with pytest.raises(MapError, match=re.escape(words)):
        load_map(tmp_path / "a.map")


def test_a_bad_line_among_scenarios_is_not_taken_for_a_trailer(tmp_path):
    lines = (MOVINGAI / "arena.map.scen").read_text().splitlines()
    (tmp_path / "a.scen").write_text("\n".join(lines[:5] + ["a citation in the middle"] + lines[5:]) + "\n")
    with pytest.raises(MapError, match="line 6 is not a scenario, and scenarios follow it .line 7"):
        load_scenarios(tmp_path / "a.scen")


def _long_paths(tmp_path: Path, n: int = 60) -> tuple[np.ndarray, list[str]]:
    """A 240 x 240 MovingAI map (10% blocked cells, seeded) and ``n`` scenario lines between
    connected cells over 150 apart, their optimal lengths (no corner cutting) printed in full."""
    rng = np.random.default_rng(11)
    occ = rng.random((240, 240)) < 0.1
    rows = ["".join("@" if b else "." for b in row) for row in occ[::-1]]
    (tmp_path / "big.map").write_text("type octile\nheight 240\nwidth 240\nmap\n" + "\n".join(rows) + "\n")
    lines = []
    while len(lines) < n:
        (sx, sy), (gx, gy) = rng.integers(0, 240, size=(2, 2))
        if occ[sy, sx] or occ[gy, gx] or math.dist((sx, sy), (gx, gy)) < 150:
            continue
        _, cost = astar_with_cost(occ, (int(sx), int(sy)), (int(gx), int(gy)), "no-corner-cut")
        if math.isfinite(cost):
            lines.append(f"0\tbig.map\t240\t240\t{sx}\t{239 - sy}\t{gx}\t{239 - gy}\t{cost!r}")
    return occ, lines


def test_reference_lengths_printed_to_six_digits_agree_and_a_real_mismatch_is_found(tmp_path):
    """A .scen printing lengths to 6 significant digits (126.225 for 126.2253967): each length's
    tolerance is half a unit in its last printed place (5e-4 there), so every one agrees with
    the expert's optimum where the fixed 1e-4 found false mismatches; a length off by 0.01 is
    still a mismatch."""
    occ, lines = _long_paths(tmp_path)
    six = [ln.rsplit("\t", 1)[0] + f"\t{float(ln.rsplit(chr(9), 1)[1]):.6g}" for ln in lines]
    (tmp_path / "six.scen").write_text("version 1\n" + "\n".join(six) + "\n")
    scens = load_scenarios(tmp_path / "six.scen")
    costs = [astar_with_cost(occ, s.start, s.goal, "no-corner-cut")[1] for s in scens]
    assert all(100 <= c < 1000 for c in costs) and {s.length_tolerance for s in scens} <= {5e-4, 5e-3, 5e-2, 0.5}
    assert sum(abs(c - s.length) > 1e-4 for c, s in zip(costs, scens)) > 20  # the fixed 1e-4 reported these
    assert sum(abs(c - s.length) > s.length_tolerance for c, s in zip(costs, scens)) == 0
    k = next(i for i, s in enumerate(scens) if s.length_tolerance == 5e-4)
    six[k] = six[k].rsplit("\t", 1)[0] + f"\t{scens[k].length + 0.01:.6g}"
    (tmp_path / "six.scen").write_text("version 1\n" + "\n".join(six) + "\n")
    scens = load_scenarios(tmp_path / "six.scen")
    assert [i for i, (c, s) in enumerate(zip(costs, scens)) if abs(c - s.length) > s.length_tolerance] == [k]
    full = load_scenarios(_write_scen(tmp_path / "full.scen", lines))
    assert {s.length_tolerance for s in full} == {1e-4}  # printed to 1e-13: the floor
    assert sum(abs(c - s.length) > 1e-9 for c, s in zip(costs, full)) == 0


def _write_scen(path: Path, lines: list[str]) -> Path:
    path.write_text("version 1\n" + "\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("text, tolerance", [("126.225", 5e-4), ("126.2253967", 1e-4), ("3", 0.5), ("1.26225e+02", 5e-4),
                                             ("48.669", 5e-4), ("7.41421356", 1e-4)])
def test_a_length_tolerance_is_half_a_unit_in_its_last_printed_place(tmp_path, text, tolerance):
    (tmp_path / "a.scen").write_text(f"version 1\n0\ta.map\t300\t300\t0\t0\t1\t1\t{text}\n")
    (s,) = load_scenarios(tmp_path / "a.scen")
    assert s.length == float(text) and s.length_tolerance == pytest.approx(tolerance, rel=1e-12)


def test_a_scenario_file_of_another_map_is_told_apart(tmp_path):
    from gridnav.maps import scenario_map_mismatch

    scens = load_scenarios(MOVINGAI / "arena.map.scen")
    assert scens[0].map_name == "arena.map"
    assert scenario_map_mismatch(scens, MOVINGAI / "arena.map") is None
    assert scenario_map_mismatch(scens, tmp_path / "den001d.map") == \
        "130 of 130 scenarios are of the map 'arena.map', not 'den001d.map'"
    text = (MOVINGAI / "arena.map.scen").read_text()
    (tmp_path / "a.scen").write_text(text.replace("\tarena.map\t", "\tmaps/dao/arena.map\t", 3))
    assert scenario_map_mismatch(load_scenarios(tmp_path / "a.scen"), "arena.map") is None
    with pytest.raises(ConfigError, match="scenarios"):
        scenario_map_mismatch([None], "arena.map")


# ----------------------------------------------------------------------------- strict arguments

def test_public_map_functions_refuse_bad_arguments_with_gridnav_errors(tmp_path):
    """Each was a raw Python exception or a wrong answer (an all-free map for a NaN threshold,
    a hash of None)."""
    arena = MOVINGAI / "arena.map"
    (tmp_path / "i.png").write_bytes((ROOT / "tests" / "data" / "ros" / "office.pgm").read_bytes())
    m = load_map(arena)
    rng = np.random.default_rng(0)
    cases = [
        (lambda: load_map(None), "path"),
        (lambda: load_map(arena, threshold="x"), "threshold"),
        (lambda: load_map(ROOT / "tests" / "data" / "ros" / "office.pgm", threshold=float("nan")), "threshold"),
        (lambda: load_map(arena, threshold=1.5), "threshold"),
        (lambda: load_map(arena, unknown_blocked="yes"), "unknown_blocked"),
        (lambda: load_scenarios(None), "path"),
        (lambda: load_scenarios(3), "path"),
        (lambda: occupancy_sha256(None), "occupancy"),
        (lambda: occupancy_sha256(np.zeros(4, bool)), "occupancy"),
        (lambda: MapSampler(None), "gmap"),
        (lambda: MapSampler(m, diagonal="sideways"), "diagonal"),
        (lambda: MapSampler(m).draw(None), "rng"),
        (lambda: MapSampler(m).draw(rng, max_attempts=1.5), "max_attempts"),
        (lambda: MapSampler(m).draw(rng, max_attempts=0), "max_attempts"),
        (lambda: MapSampler(m).draw(rng, min_distance=float("nan")), "min_distance"),
        (lambda: MapSampler(m).draw(rng, min_distance=-1), "min_distance"),
        (lambda: draw_world(m.occupancy, rng), "gmap"),
        (lambda: draw_world(m, 7), "rng"),
        (lambda: GridMap(np.zeros(5), "ascii", None), "occupancy"),
    ]
    for call, field in cases:
        with pytest.raises(ConfigError) as e:
            call()
        assert str(e.value).startswith(field + ":") and "\n" not in str(e.value), (field, e.value)
    assert MapSampler(m).draw(rng, min_distance=3, max_attempts=5)  # good arguments still draw


def test_a_map_environment_bounds_its_distance_by_the_map():
    """min_distance on a 256 x 256 map was refused by a bound from the unused default size 20
    (26.87 cells); the bound is the map's own diagonal."""
    import gymnasium

    import gridnav  # noqa: F401  (registers the environments)

    m = GridMap(np.zeros((256, 256), dtype=bool), "ascii", None)
    env = gymnasium.make("gridnav/GridNav-v0", map=m, min_distance=100)
    env.reset(seed=0)
    env.close()
    with pytest.raises(ConfigError, match="min_distance: 400 .* 360.62"):
        gymnasium.make("gridnav/GridNav-v0", map=m, min_distance=400)


def test_a_copied_map_folder_reads_the_same(tmp_path):
    """The ROS maps of tests/data/ros read unchanged through the new YAML and image readers."""
    shutil.copytree(ROOT / "tests" / "data" / "ros", tmp_path / "ros")
    m = load_map(tmp_path / "ros" / "office.yaml")
    assert (m.width, m.height, m.resolution, m.origin) == (24, 14, 0.05, (-0.6, -0.35, 0.0))
    assert int(m.occupancy.sum()) == 2 * 24 + 2 * 12 + 8 + 9 + 16


def test_the_commands_say_what_they_ignored_after_a_map_and_its_scenarios(tmp_path, capsys):
    from gridnav.app.cli import main

    data = ROOT / "tests" / "data" / "movingai"
    citation = "\nThe map and its scenarios are from the MovingAI benchmarks.\nPlease cite: N. Sturtevant, 2012.\n"
    m, s = tmp_path / "arena.map", tmp_path / "arena.map.scen"
    m.write_text((data / "arena.map").read_text() + citation)
    s.write_text((data / "arena.map.scen").read_text() + citation)
    rc = main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(s)])
    out, err = capsys.readouterr()
    assert rc == 0 and "130 scenarios" in out
    notes = [ln for ln in err.splitlines() if ln.startswith("gridnav: note: ") and "text after" in ln]
    assert len(notes) == 2 and "arena.map'" in notes[0] and "arena.map.scen'" in notes[1], err
