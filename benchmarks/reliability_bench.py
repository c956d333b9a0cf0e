"""Reliability sweep (issue 16): every class of bad input over every subcommand, run as a user runs it.

Each case is one ``heteronav ...`` subprocess with a wall-clock timeout and an address-space limit
(``RLIMIT_AS``, set by a launcher that then execs the command); its peak resident memory comes from ``wait4``'s rusage. A
case of bad input passes when the command

- exits non-zero (a *wrong exit 0* otherwise),
- prints no ``Traceback`` and no bare ``Aborted!``, and is not killed by a signal (a *traceback*),
- leaves its ``--out`` as it was before and no staging / temporary leftovers beside it (a *partial
  output* otherwise),
- ends before the timeout (a *hang* otherwise),
- stays under ``--memory-gb`` of peak resident memory.

Cases that must *succeed* (a ``[`` in a path: plain messages) pass when they exit like the valid
control run of the same command. Valid control runs check that the sweep's own inputs work.

The interrupt trials start ``heteronav survey`` (and ``heteronav mission`` unless ``--quick``) into
an ``--out`` that holds a previous output, send SIGINT or SIGTERM at a moment drawn by a seeded
``numpy.random.default_rng`` over the run's duration, and check that ``--out`` is afterwards either
exactly as before (same files, same bytes) or complete (the file list of an uninterrupted run; for
``survey``, whose output is deterministic, the same bytes), with no leftovers.

Run: ``python benchmarks/reliability_bench.py`` (a few minutes; ``--quick`` for the representative
subset the test suite runs, ``--workers 2``). Writes ``benchmarks/results/reliability.{json,md}``.
Inputs are built in a temporary folder outside the repository (nothing of ``../shared/data`` is
copied into the repository).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

EXE = str(Path(sys.executable).with_name("heteronav"))
STAGING_TAG = ".heteronav-staging."
TEMP_TAG = ".heteronav-tmp."
# ../shared/data beside the repository (a worktree under wt/ also looks one level further up)
SHARED = next((c for c in (HERE.parents[1] / "shared" / "data", HERE.parents[2] / "shared" / "data") if c.is_dir()),
              HERE.parents[1] / "shared" / "data")

SMALL_SCENE = """\
name: small
seed: 5
width_m: 2.0
height_m: 2.0
resolution_m: 0.01
n_hills: 1
hill_height_m: [0.08, 0.10]
hill_radius_m: [0.12, 0.14]
n_pits: 1
pit_depth_m: [0.08, 0.10]
pit_radius_m: [0.12, 0.14]
n_boxes: 1
box_size_m: [0.10, 0.14]
n_walls: 0
min_start_goal_m: 1.2
clearance_m: 0.2
camera: {width_px: 160, height_px: 120, hfov_deg: 70.0}
survey: {altitude_m: 1.2, overlap: 0.6, side_overlap: 0.45}
"""


#: Commands whose exit code 1 comes with a complete output that reports the failure.
REPORTING = ("plan", "mission", "demo")


@dataclass
class Case:
    """One command line. ``expect``: "error" (bad input) or "ok" (must succeed like its control)."""

    id: str
    cls: str
    command: str
    argv: list[str]
    expect: str = "error"
    out: str | None = None  # the output path whose state is checked
    quick: bool = False  # part of the representative subset (the test suite's)
    timeout_s: float | None = None


@dataclass
class Outcome:
    id: str
    cls: str
    command: str
    expect: str
    rc: int | None
    wall_s: float
    peak_rss_mb: float
    traceback: bool = False
    wrong_exit_0: bool = False
    partial_output: bool = False
    hang: bool = False
    over_memory: bool = False
    one_line: bool = True
    ok: bool = True
    message: str = ""
    notes: list[str] = field(default_factory=list)
    argv: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ inputs


def _png_bomb(path: Path, w: int, h: int) -> Path:
    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 0, 0, 0, 0])
    chunk = b"IHDR" + ihdr
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + len(ihdr).to_bytes(4, "big") + chunk
                     + zlib.crc32(chunk).to_bytes(4, "big") + b"\0\0\0\0IEND" + zlib.crc32(b"IEND").to_bytes(4, "big"))
    return path


def _npz_declaring(path: Path, shape, key: str = "elevation") -> Path:
    import io
    import zipfile

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": tuple(shape)})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(f"{key}.npy", buf.getvalue())
    return path


def _npy_declaring(path: Path, shape) -> Path:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": tuple(shape)})
    path.write_bytes(buf.getvalue())
    return path


def _run(argv, **kw):
    return subprocess.run([EXE, *argv], capture_output=True, text=True, timeout=600, **kw)


def build_inputs(work: Path, rng: np.random.Generator, *, survey: bool = True) -> dict:
    """Valid inputs of every command (and the small survey folder the folder cases damage)."""
    import cv2

    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.terrain import terrain_map_from_elevation

    fx: dict = {}
    d = work / "valid"
    d.mkdir(parents=True)
    img = np.full((40, 40), 255, np.uint8)
    img[10:30, 18:22] = 0
    cv2.imwrite(str(d / "map.png"), img)
    fx["map"] = d / "map.png"
    z = rng.normal(0, 0.01, (30, 30)).astype(np.float32)
    terrain_map_from_elevation(z, GridSpec((30, 30), 0.05, (0.025, 1.475))).save_npz(d / "terrain.npz")
    fx["terrain"] = d / "terrain.npz"
    np.save(d / "dem.npy", rng.normal(100, 0.5, (40, 40)))
    fx["dem"] = d / "dem.npy"
    cam = {"width": 64, "height": 48, "K": [[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]], "dist": [0, 0, 0, 0, 0]}
    (d / "camera.json").write_text(json.dumps(cam))
    fx["camera"] = d / "camera.json"
    # a rectified pair: the right view is the left shifted by 4 px
    tex = cv2.resize(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), (128, 96), interpolation=cv2.INTER_CUBIC)
    cv2.imwrite(str(d / "left.png"), tex)
    cv2.imwrite(str(d / "right.png"), np.roll(tex, -4, axis=1))
    fx["left"], fx["right"] = d / "left.png", d / "right.png"
    # DLT points of a known camera
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    X = rng.uniform(-1, 1, (10, 3)) + [0, 0, 5]
    uv = (K @ X.T).T
    uv = uv[:, :2] / uv[:, 2:]
    (d / "points.csv").write_text("X,Y,Z,u,v\n" + "".join(",".join(f"{v:.6f}" for v in [*a, *b]) + "\n"
                                                          for a, b in zip(X, uv)))
    fx["points"] = d / "points.csv"
    (d / "waypoints.csv").write_text("x_m,y_m\n0,0\n1,0\n1,1\n")
    fx["waypoints"] = d / "waypoints.csv"
    r = _run(["sysid", "log", "--out", str(d / "flight.csv"), "--duration-s", "20", "--rate-hz", "100"])
    if r.returncode != 0:
        raise RuntimeError(f"sysid log failed: {r.stderr}")
    fx["log"] = d / "flight.csv"
    (d / "scene.yaml").write_text(SMALL_SCENE)
    fx["scene_config"] = d / "scene.yaml"
    (d / "rules.yaml").write_text("max_slope_deg: 20\n")
    fx["rules"] = d / "rules.yaml"
    r = _run(["mission", "--print-config"])
    (d / "mission.toml").write_text(r.stdout)
    fx["mission_config"] = d / "mission.toml"
    # a Middlebury-like stereo folder
    sd = d / "stereo_data" / "s1"
    sd.mkdir(parents=True)
    shutil.copy(fx["left"], sd / "im0.png")
    shutil.copy(fx["right"], sd / "im1.png")
    np.save(sd / "disp0.npy", np.full((96, 128), 4.0, np.float32))
    (sd / "meta.json").write_text(json.dumps({"left": "im0.png", "right": "im1.png", "disparity_left": "disp0.npy",
                                              "max_disparity": 16}))
    fx["stereo_data"] = d / "stereo_data"
    # a folder of images for sfm (two shots of the texture, shifted)
    im = d / "sfm_images"
    im.mkdir()
    cv2.imwrite(str(im / "a.png"), tex)
    cv2.imwrite(str(im / "b.png"), np.roll(tex, -6, axis=1))
    fx["sfm_images"] = im
    (d / "sfm_camera.json").write_text(json.dumps({"width": 128, "height": 96, "K": [[100.0, 0, 63.5], [0, 100.0, 47.5],
                                                                                      [0, 0, 1]]}))
    fx["sfm_camera"] = d / "sfm_camera.json"
    # real geotagged JPEGs (read from ../shared/data, never copied into the repository)
    seneca = SHARED / "aerial" / "seneca" / "images"
    if seneca.is_dir():
        jpgs = sorted(seneca.glob("*.jpg"))[:2]
        jd = work / "jpegs"
        jd.mkdir()
        for j in jpgs:
            shutil.copy(j, jd / j.name)
        fx["jpegs"] = jd
    if survey:
        r = _run(["survey", "--config", str(fx["scene_config"]), "--out", str(d / "survey")])
        if r.returncode != 0:
            raise RuntimeError(f"survey failed: {r.stderr}")
        fx["survey"] = d / "survey"
    return fx


# ------------------------------------------------------------------ bad variants of files


class Maker:
    """Writes the bad inputs of the sweep into ``root`` (one file or folder per variant)."""

    def __init__(self, root: Path, rng: np.random.Generator) -> None:
        self.root = root
        self.rng = rng
        root.mkdir(parents=True, exist_ok=True)
        self.n = 0

    def path(self, name: str) -> Path:
        self.n += 1
        d = self.root / f"v{self.n:03d}"
        d.mkdir()
        return d / name

    def bytes(self, name: str, data: bytes) -> Path:
        p = self.path(name)
        p.write_bytes(data)
        return p

    def text(self, name: str, text: str) -> Path:
        return self.bytes(name, text.encode("utf-8"))

    def file_variants(self, valid: Path, text: bool = False, config: bool = False) -> dict[str, tuple[str, Path]]:
        """(class, path) of the damaged copies of one input file. Text files are not truncated or
        bit-flipped (a shorter text is often still valid); an empty config means its defaults."""
        raw = valid.read_bytes()
        out = {
            "empty": ("damaged_file", self.bytes(valid.name, b"")),
            "random": ("damaged_file", self.bytes(valid.name, self.rng.integers(0, 256, 2000, dtype=np.uint8).tobytes())),
            "truncated": ("damaged_file", self.bytes(valid.name, raw[: max(1, len(raw) // 2)])),
            "missing": ("damaged_file", self.path(valid.name)),
            "directory": ("special_file", self.path(valid.name)),
            "fifo": ("special_file", self.path(valid.name)),
        }
        out["directory"][1].mkdir()
        os.mkfifo(out["fifo"][1])
        flipped = bytearray(raw)
        for i in self.rng.integers(0, len(raw), 8):
            flipped[i] ^= 0xFF
        out["bitflips"] = ("damaged_file", self.bytes(valid.name, bytes(flipped)))
        if text:
            del out["truncated"], out["bitflips"]
        if config:
            del out["empty"]
        return out

    def folder_copy(self, src: Path) -> Path:
        p = self.path(src.name)
        shutil.copytree(src, p, symlinks=True)
        return p

    def markup(self, valid: Path) -> Path:
        """A copy of ``valid`` in a folder whose name is Rich markup."""
        self.n += 1
        d = self.root / f"v{self.n:03d}" / "[bold red]x[/]"
        d.mkdir(parents=True)
        if valid.is_dir():
            shutil.copytree(valid, d / valid.name)
        else:
            shutil.copy(valid, d / valid.name)
        return d / valid.name


# ------------------------------------------------------------------ the cases


def _survey_variants(mk: Maker, survey: Path) -> list[tuple[str, str, Path]]:
    """(id, class, folder) of damaged copies of a survey folder."""
    out = []

    def variant(vid, cls, edit):
        f = mk.folder_copy(survey)
        edit(f)
        out.append((vid, cls, f))

    def telemetry(f, col, value, row=1, name="telemetry.csv"):
        lines = (f / name).read_text().splitlines()
        head = lines[0].split(",")
        cells = lines[row].split(",")
        cells[head.index(col)] = value
        lines[row] = ",".join(cells)
        (f / name).write_text("\n".join(lines) + "\n")

    def npy(f, name, arr):
        np.save(f / "truth" / name, arr)

    variant("telemetry_z_zero", "non_positive_height", lambda f: telemetry(f, "z_m", "0"))
    variant("telemetry_z_negative", "non_positive_height", lambda f: telemetry(f, "z_m", "-1.2"))
    variant("telemetry_nan", "nan_value", lambda f: telemetry(f, "x_m", "nan"))
    variant("telemetry_1e300", "out_of_range", lambda f: telemetry(f, "x_m", "1e300"))
    variant("telemetry_text", "damaged_file", lambda f: telemetry(f, "y_m", "abc"))
    shot = survey / "images" / "shot_0001.png"  # an existing image outside the damaged copy
    variant("telemetry_escape", "path_escape",
            lambda f: telemetry(f, "image", os.path.relpath(shot, f / "images")))
    variant("telemetry_absolute", "path_escape", lambda f: telemetry(f, "image", "/etc/hostname"))
    variant("telemetry_random", "damaged_file",
            lambda f: (f / "telemetry.csv").write_bytes(mk.rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()))
    variant("telemetry_empty", "damaged_file", lambda f: (f / "telemetry.csv").write_bytes(b""))
    variant("camera_nan_k", "nan_value", lambda f: (f / "camera.json").write_text(
        json.dumps({**json.loads((f / "camera.json").read_text()), "K": [[float("nan"), 0, 1], [0, 1, 1], [0, 0, 1]]})))
    variant("camera_random", "damaged_file",
            lambda f: (f / "camera.json").write_bytes(mk.rng.integers(0, 256, 500, dtype=np.uint8).tobytes()))
    variant("image_truncated", "damaged_file", lambda f: (f / "images" / "shot_0001.png").write_bytes(
        (f / "images" / "shot_0001.png").read_bytes()[:300]))
    variant("image_bomb", "resource", lambda f: _png_bomb(f / "images" / "shot_0001.png", 30000, 30000))
    variant("rig_escape", "path_escape", lambda f: (f / "stereo" / "rig.json").write_text(
        (f / "stereo" / "rig.json").read_text().replace('"shot_0000.png"', json.dumps(os.path.relpath(
        survey / "images" / "shot_0000.png", f / "images")))))
    variant("rig_random", "damaged_file",
            lambda f: (f / "stereo" / "rig.json").write_bytes(mk.rng.integers(0, 256, 500, dtype=np.uint8).tobytes()))
    variant("truth_surface_shape", "wrong_shape", lambda f: npy(f, "surface.npy", np.zeros((7, 5), np.float32)))
    variant("truth_elevation_rank", "wrong_shape", lambda f: npy(f, "elevation.npy", np.zeros((4, 4, 4), np.float32)))
    variant("truth_elevation_1d", "wrong_shape", lambda f: npy(f, "elevation.npy", np.zeros(200, np.float32)))
    variant("truth_surface_transposed", "wrong_shape", lambda f: npy(
        f, "surface.npy", np.load(f / "truth" / "surface.npy")[:-1].T.copy()))
    variant("truth_hazard_size", "wrong_shape", lambda f: __import__("cv2").imwrite(
        str(f / "truth" / "hazard.png"), np.zeros((10, 13), np.uint8)))
    variant("truth_scene_json_obstacle", "damaged_file", lambda f: (f / "truth" / "scene.json").write_text(
        json.dumps({**json.loads((f / "truth" / "scene.json").read_text()), "obstacles": [{"kind": "box", "x_m": 1, "y_m": 1}]})))
    variant("truth_disparity_shape", "wrong_shape", lambda f: np.save(
        f / "stereo" / "pair_0000_disparity.npy", np.zeros((5, 9), np.float32)))
    variant("truth_poses_z_negative", "non_positive_height",
            lambda f: telemetry(f, "z_m", "-1.2", name="truth/poses.csv"))
    return out


def build_cases(fx: dict, mk: Maker, outs: Path) -> list[Case]:
    cases: list[Case] = []
    n = [0]

    def out(kind: str = "dir") -> str:
        n[0] += 1
        return str(outs / f"o{n[0]:03d}" / ("out" if kind == "dir" else f"out.{kind}"))

    def add(cid, cls, command, argv, expect="error", out_path=None, quick=False, timeout_s=None):
        cases.append(Case(cid, cls, command, [str(a) for a in argv], expect, out_path, quick, timeout_s))

    # ---- file slots of every command: damaged, special (FIFO, folder), markup in the path
    slots = [
        ("plan", "map_png", fx["map"], lambda p, o: ["plan", "--map", p, "--occupancy", "--start", "1,1", "--goal", "38,38", "--out", o]),
        ("plan", "terrain_npz", fx["terrain"], lambda p, o: ["plan", "--map", p, "--terrain", "--start", "1,1", "--goal", "28,28", "--out", o]),
        ("plan", "dem_npy", fx["dem"], lambda p, o: ["plan", "--dem", p, "--resolution", "1", "--start", "1,1", "--goal", "38,38", "--out", o]),
        ("plan", "rules_yaml", fx["rules"], lambda p, o: ["plan", "--dem", fx["dem"], "--resolution", "1", "--config", p, "--start", "1,1", "--goal", "38,38", "--out", o]),
        ("terrain", "dem_npy", fx["dem"], lambda p, o: ["terrain", "--dem", p, "--resolution", "1", "--out", o]),
        ("disparity", "left_png", fx["left"], lambda p, o: ["disparity", p, fx["right"], "--out", o + ".npy", "--max-disp", "16"]),
        ("disparity", "right_png", fx["right"], lambda p, o: ["disparity", fx["left"], p, "--out", o + ".npy", "--max-disp", "16"]),
        ("sfm", "calib_json", fx["sfm_camera"], lambda p, o: ["sfm", fx["sfm_images"], "--calib", p, "--out", o]),
        ("calibrate dlt", "points_csv", fx["points"], lambda p, o: ["calibrate", "dlt", p, "--out", o + ".json"]),
        ("ugv track", "path_csv", fx["waypoints"], lambda p, o: ["ugv", "track", "--path", p, "--json", o + ".json"]),
        ("sysid fit", "log_csv", fx["log"], lambda p, o: ["sysid", "fit", p, "--out", o]),
        ("survey", "config_yaml", fx["scene_config"], lambda p, o: ["survey", "--config", p, "--out", o]),
        ("mission", "config_toml", fx["mission_config"], lambda p, o: ["mission", "--scene", "lab", "--config", p, "--out", o]),
        ("import-bag", "bag", fx["log"], lambda p, o: ["import-bag", p, "--out", o]),
    ]
    if "survey" in fx:
        slots.append(("stitch", "camera_json", fx["camera"], lambda p, o: ["stitch", fx["jpegs"], "--camera", p, "--out", o])
                     if "jpegs" in fx else None)
    quick_slots = {("plan", "terrain_npz"), ("plan", "map_png"), ("calibrate dlt", "points_csv"), ("sysid fit", "log_csv")}
    for slot in filter(None, slots):
        command, sname, valid, argv = slot
        text = valid.suffix in (".csv", ".json", ".yaml", ".toml")
        config = sname in ("rules_yaml", "config_yaml", "config_toml")
        for vname, (cls, p) in mk.file_variants(valid, text=text, config=config).items():
            if command == "import-bag" and vname in ("truncated", "bitflips"):
                continue  # a flight CSV is not a bag in any case: covered by random
            o = out()
            exp = "any" if vname == "bitflips" else "error"  # flipped data bytes may still be a valid file
            add(f"{command}:{sname}:{vname}", cls, command, argv(str(p), o), exp, o,
                quick=(command, sname) in quick_slots and vname in ("empty", "truncated", "fifo"))
        if command not in ("mission", "import-bag", "survey"):
            o = out()
            add(f"{command}:{sname}:markup", "markup", command, argv(str(mk.markup(valid)), o), "ok", o,
                quick=(command, sname) == ("plan", "map_png"))

    # ---- resource exhaustion from small files
    bomb = _png_bomb(mk.path("bomb.png"), 30000, 30000)
    o = out()
    add("plan:map_png:30000x30000", "resource", "plan", ["plan", "--map", bomb, "--occupancy", "--start", "1,1", "--goal", "2,2", "--out", o], out_path=o, quick=True)
    o = out()
    add("disparity:left:30000x30000", "resource", "disparity", ["disparity", bomb, bomb, "--out", o + ".npy"], out_path=o + ".npy")
    huge = _npz_declaring(mk.path("huge.npz"), (65536, 32768))
    o = out()
    add("plan:terrain_npz:16GiB", "resource", "plan", ["plan", "--map", huge, "--terrain", "--start", "1,1", "--goal", "2,2", "--out", o], out_path=o, quick=True)
    huge_npy = _npy_declaring(mk.path("huge.npy"), (65536, 32768))
    for cmd in (["plan", "--dem", huge_npy, "--resolution", "1", "--start", "1,1", "--goal", "2,2"], ["terrain", "--dem", huge_npy, "--resolution", "1"]):
        o = out()
        add(f"{cmd[0]}:dem_npy:16GiB", "resource", cmd[0], [*cmd, "--out", o], out_path=o)
    o = out()
    add("ugv track:waypoint_1e12", "resource", "ugv track", ["ugv", "track", "--path", mk.text("wp.csv", "x_m,y_m\n0,0\n1e12,0\n"), "--json", o + ".json"], out_path=o + ".json", quick=True)
    o = out()
    add("sysid log:duration_1e12", "resource", "sysid log", ["sysid", "log", "--out", o + ".csv", "--duration-s", "1e12"], out_path=o + ".csv")
    o = out()
    add("sysid log:rate_1e12", "resource", "sysid log", ["sysid", "log", "--out", o + ".csv", "--rate-hz", "1e12"], out_path=o + ".csv")
    o = out()
    add("land:trials_1e9", "resource", "land", ["land", "--trials", "1000000000", "--json", o + ".json"], out_path=o + ".json")
    o = out()
    add("mission:movers_1e9", "resource", "mission", ["mission", "--scene", "lab", "--movers", "1000000000", "--out", o], out_path=o)
    o = out()
    add("stitch:resolution_1e-9", "resource", "stitch", ["stitch", fx.get("survey", fx["sfm_images"]), "--resolution", "1e-9", "--out", o], out_path=o)
    o = out()
    add("terrain:resolution_1e-9", "resource", "terrain", ["terrain", fx.get("survey", fx["sfm_images"]), "--resolution", "1e-9", "--out", o], out_path=o)

    # ---- scene configs: counts, ranges, heights
    base = SMALL_SCENE
    for cid, cls, edit in [
        ("n_hills_2.7", "out_of_range", ("n_hills: 1", "n_hills: 2.7")),
        ("n_hills_1e9", "resource", ("n_hills: 1", "n_hills: 1000000000")),
        ("hill_height_nan", "nan_value", ("hill_height_m: [0.08, 0.10]", "hill_height_m: [.nan, 0.10]")),
        ("hill_radius_inf", "nan_value", ("hill_radius_m: [0.12, 0.14]", "hill_radius_m: [0.12, .inf]")),
        ("resolution_tiny", "resource", ("resolution_m: 0.01", "resolution_m: 0.000001")),
        ("altitude_zero", "non_positive_height", ("altitude_m: 1.2", "altitude_m: 0")),
        ("altitude_negative", "non_positive_height", ("altitude_m: 1.2", "altitude_m: -3")),
        ("overlap_1.5", "out_of_range", ("overlap: 0.6", "overlap: 1.5")),
        ("camera_width_1e9", "resource", ("width_px: 160", "width_px: 1000000000")),
        ("unknown_key", "damaged_file", ("n_walls: 0", "n_walls: 0\nn_walz: 3")),
        ("width_negative", "out_of_range", ("width_m: 2.0", "width_m: -2.0")),
    ]:
        p = mk.text("scene.yaml", base.replace(*edit))
        assert p.read_text() != base, cid
        o = out()
        add(f"survey:config:{cid}", cls, "survey", ["survey", "--config", p, "--out", o], out_path=o,
            quick=cid in ("n_hills_1e9", "hill_height_nan", "altitude_zero"))
    p = mk.text("scene.yaml", base + "obstacles:\n  - {kind: box, x_m: 1.0, y_m: 1.0, height_m: 0.1}\n")
    o = out()
    add("survey:config:obstacle_without_size", "damaged_file", "survey", ["survey", "--config", p, "--out", o], out_path=o)

    # ---- option values: NaN, out of range, negative seeds, heights
    opt_cases = [
        ("survey", "nan_value", ["survey", "lab", "--overlap", "nan"]),
        ("survey", "out_of_range", ["survey", "lab", "--overlap", "1.5"]),
        ("survey", "non_positive_height", ["survey", "lab", "--altitude", "0"]),
        ("survey", "non_positive_height", ["survey", "lab", "--altitude", "-2"]),
        ("survey", "out_of_range", ["survey", "lab", "--seed", "-1"]),
        ("survey", "out_of_range", ["survey", "lab", "--gps-sigma", "-1"]),
        ("survey", "nan_value", ["survey", "lab", "--attitude-sigma", "nan"]),
        ("survey", "out_of_range", ["survey", "no_such_scene"]),
        ("render", "nan_value", ["render", "lab", "--pose", "nan,1,1,0,0,0"]),
        ("render", "non_positive_height", ["render", "lab", "--pose", "1,1,0,0,0,0"]),
        ("render", "non_positive_height", ["render", "lab", "--pose", "1,1,-1,0,0,0"]),
        ("render", "out_of_range", ["render", "lab", "--pose", "1,1,1e12,0,0,0"]),
        ("render", "damaged_file", ["render", "lab", "--pose", "1,1"]),
        ("plan", "nan_value", ["plan", "--map", fx["map"], "--occupancy", "--start", "nan,1", "--goal", "38,38"]),
        ("plan", "out_of_range", ["plan", "--map", fx["map"], "--occupancy", "--start", "1e12,1", "--goal", "38,38"]),
        ("plan", "out_of_range", ["plan", "--map", fx["map"], "--occupancy", "--resolution", "0", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "nan_value", ["plan", "--map", fx["map"], "--occupancy", "--resolution", "nan", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "any:resource", ["plan", "--map", fx["map"], "--occupancy", "--resolution", "1e-12", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "nan_value", ["plan", "--map", fx["map"], "--occupancy", "--robot-radius", "nan", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "out_of_range", ["plan", "--map", fx["map"], "--occupancy", "--robot-radius", "-1", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "out_of_range", ["plan", "--map", fx["map"], "--occupancy", "--planner", "nope", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "out_of_range", ["plan", "--map", fx["map"], "--occupancy", "--option", "rng=-1", "--planner", "prm", "--start", "1,1", "--goal", "38,38"]),
        ("plan", "nan_value", ["plan", "--dem", fx["dem"], "--resolution", "1", "--max-slope-deg", "nan", "--start", "1,1", "--goal", "38,38"]),
        ("disparity", "out_of_range", ["disparity", fx["left"], fx["right"], "--max-disp", "0"]),
        ("disparity", "out_of_range", ["disparity", fx["left"], fx["right"], "--max-disp", "-8"]),
        ("disparity", "resource", ["disparity", fx["left"], fx["right"], "--max-disp", "1000000000"]),
        ("disparity", "out_of_range", ["disparity", fx["left"], fx["right"], "--min-disp", "-5"]),
        ("disparity", "out_of_range", ["disparity", fx["left"], fx["right"], "--method", "nope"]),
        ("disparity", "wrong_shape", ["disparity", fx["left"], fx["map"]]),
        ("land", "out_of_range", ["land", "--trials", "0"]),
        ("land", "out_of_range", ["land", "--trials", "-3"]),
        ("land", "nan_value", ["land", "--ugv-speed", "nan"]),
        ("land", "out_of_range", ["land", "--ugv-speed", "-1"]),
        ("land", "out_of_range", ["land", "--frame-rate", "0"]),
        ("land", "out_of_range", ["land", "--path", "zigzag"]),
        ("land", "out_of_range", ["land", "--seed", "-1"]),
        ("ugv track", "nan_value", ["ugv", "track", "--speed", "nan"]),
        ("ugv track", "out_of_range", ["ugv", "track", "--speed", "0"]),
        ("ugv track", "out_of_range", ["ugv", "track", "--slip", "1.5"]),
        ("ugv track", "out_of_range", ["ugv", "track", "--noise-m", "-1"]),
        ("ugv track", "any:resource", ["ugv", "track", "--delay-s", "1e9"]),  # documented: never acting
        ("ugv track", "out_of_range", ["ugv", "track", "--controller", "nope"]),
        ("ugv track", "out_of_range", ["ugv", "track", "--seed", "-1"]),
        ("ugv track", "nan_value", ["ugv", "track", "--path", mk.text("wp.csv", "x_m,y_m\n0,0\nnan,1\n")]),
        ("sysid log", "out_of_range", ["sysid", "log", "--seed", "-1"]),
        ("sysid log", "out_of_range", ["sysid", "log", "--duration-s", "0"]),
        ("sysid log", "nan_value", ["sysid", "log", "--duration-s", "nan"]),
        ("sysid log", "out_of_range", ["sysid", "log", "--rate-hz", "0"]),
        ("sysid log", "out_of_range", ["sysid", "log", "--scenario", "nope"]),
        ("sysid fit", "out_of_range", ["sysid", "fit", fx["log"], "--mass-kg", "0"]),
        ("sysid fit", "nan_value", ["sysid", "fit", fx["log"], "--mass-kg", "nan"]),
        ("sysid fit", "out_of_range", ["sysid", "fit", fx["log"], "--arm-m", "-1"]),
        ("calibrate dlt", "out_of_range", ["calibrate", "dlt", mk.text("p.csv", "X,Y,Z,u,v\n" + "".join(
            f"{1e300 * (i + 1)},{i},{i * i},{i},{2 * i}\n" for i in range(8)))]),
        ("calibrate dlt", "nan_value", ["calibrate", "dlt", mk.text("p.csv", "X,Y,Z,u,v\n" + "".join(
            f"{i},nan,{i * i},{i},{2 * i}\n" for i in range(8)))]),
        ("calibrate dlt", "out_of_range", ["calibrate", "dlt", mk.text("p.csv", "X,Y,Z,u,v\n1,2,3,4,5\n")]),
        ("scene show", "out_of_range", ["scene", "show", "no_such_scene"]),
        ("scene show", "out_of_range", ["scene", "show", "lab", "--seed", "-1"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--seed", "-1"]),
        ("mission", "out_of_range", ["mission", "--scene", "no_such_scene"]),
        ("mission", "nan_value", ["mission", "--scene", "lab", "--start-m", "nan,1"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--start-latlon", "91,0"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--movers", "-1"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--planner", "nope"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--stitch", "nope"]),
        ("mission", "out_of_range", ["mission", "--scene", "lab", "--ugv", "nope:x"]),
        ("demo", "out_of_range", ["demo", "--scene", "no_such_scene"]),
        ("stereo eval", "out_of_range", ["stereo", "eval", fx["stereo_data"], "--method", "nope"]),
        ("tello-sim", "out_of_range", ["tello-sim", "--port", "70000", "--duration", "1"]),
        ("tello-sim", "out_of_range", ["tello-sim", "--time-scale", "0", "--duration", "1"]),
        ("tello-sim", "nan_value", ["tello-sim", "--duration", "nan"]),
        ("tello-sim", "out_of_range", ["tello-sim", "--scene", "no_such_scene", "--duration", "1"]),
        ("rover-sim", "out_of_range", ["rover-sim", "--mavlink", "udpin:127.0.0.1:14997", "--speed", "-1", "--duration", "1"]),
        ("rover-sim", "nan_value", ["rover-sim", "--mavlink", "udpin:127.0.0.1:14998", "--time-scale", "nan", "--duration", "1"]),
        ("rover-sim", "out_of_range", ["rover-sim", "--mavlink", "nonsense", "--duration", "1"]),
        ("import-bag", "out_of_range", ["import-bag", mk.path("missing.bag"), "--tolerance", "-1"]),
        ("bench movingai", "out_of_range", ["bench", "movingai", mk.path("maps"), "--limit", "-1"]),
        ("bench planners", "out_of_range", ["bench", "planners", "--scene", "no_such_scene"]),
        ("stereo eval-sim", "out_of_range", ["stereo", "eval-sim", "no_such_scene"]),
        ("stereo eval-sim", "out_of_range", ["stereo", "eval-sim", "lab", "--pairs", "-1"]),
        ("stereo eval-sim", "out_of_range", ["stereo", "eval-sim", "lab", "--seed", "-1"]),
    ]
    quick_opts = {("sysid log", "--seed"), ("render", "1,1,0,0,0,0"), ("plan", "nan,1")}
    for k, (command, cls, argv) in enumerate(opt_cases):
        argv = list(argv)
        o = None
        if command in ("survey", "plan", "mission", "demo", "sysid fit"):
            o = out()
            argv += ["--out", o]
        elif command in ("render",):
            o = out("png")
            argv += ["--out", o]
        elif command in ("disparity",):
            o = out("npy")
            argv += ["--out", o]
        elif command in ("land", "ugv track", "stereo eval", "bench movingai", "bench planners", "stereo eval-sim"):
            o = out("json")
            argv += ["--json", o]
        elif command == "sysid log":
            o = out("csv")
            argv += ["--out", o]
        elif command == "import-bag":
            o = out()
            argv += ["--out", o]
        quick = any(c == command and key in " ".join(map(str, argv)) for c, key in quick_opts)
        expect = "any" if cls.startswith("any:") else "error"  # a valid, if odd, request
        add(f"{command}:option:{k:02d}:{' '.join(str(a) for a in argv[1:4] if not str(a).startswith(str(mk.root)))}",
            cls.removeprefix("any:"), command, argv, expect, out_path=o, quick=quick)

    # ---- survey folders: telemetry, camera, images, rig, truth (stitch, terrain, mission, stereo eval-sim)
    if "survey" in fx:
        for vid, cls, folder in _survey_variants(mk, fx["survey"]):
            for command, extra in (("stitch", ["--eval"]), ("terrain", ["--eval", "--disparity", "truth"]),
                                   ("mission", [])):
                if vid.startswith("truth_disparity") and command != "terrain":
                    continue
                if vid.startswith("truth_poses") and command != "terrain":
                    continue
                o = out()
                argv = [*command.split(), *(["--survey"] if command == "mission" else []), folder, *extra, "--out", o]
                if vid.startswith("truth_poses"):
                    argv += ["--poses", "truth"]
                # terrain from the true disparities of a rig survey decodes no shot
                expect = "any" if (vid == "image_truncated" and command == "terrain") else "error"
                add(f"{command}:survey:{vid}", cls, command, argv, expect, out_path=o, timeout_s=240,
                    quick=False)
        o = out()
        add("stitch:survey:markup", "markup", "stitch", ["stitch", mk.markup(fx["survey"]), "--out", o], "ok", o)
    if "jpegs" in fx:
        for vid, edit in (("exif_truncated", lambda raw: raw[:2000]), ("exif_damaged", lambda raw: raw[:30] + bytes(200) + raw[230:]),
                          ("exif_random_app1", lambda raw: raw[:4] + mk.rng.integers(0, 256, 3000, dtype=np.uint8).tobytes() + raw[3004:])):
            f = mk.folder_copy(fx["jpegs"])
            j = sorted(f.glob("*.jpg"))[0]
            j.write_bytes(edit(j.read_bytes()))
            for command in ("stitch", "mission"):
                if vid == "exif_damaged" and command == "mission":
                    continue
                o = out()
                argv = ["stitch", f, "--out", o] if command == "stitch" else ["mission", "--survey", f, "--out", o]
                add(f"{command}:jpegs:{vid}", "damaged_file", command, argv, "any" if vid == "exif_damaged" else "error",
                    out_path=o, timeout_s=300,
                    quick=command == "stitch" and vid == "exif_truncated")

    # ---- stereo folders: names escaping, wrong shapes
    sd = fx["stereo_data"] / "s1"
    for vid, cls, meta in (("meta_escape", "path_escape", {"left": "../../../../valid/stereo_data/s1/im0.png"}),
                           ("meta_absolute", "path_escape", {"left": "/etc/hostname"}),
                           ("gt_shape", "wrong_shape", {"disparity_left": "bad.npy"}),
                           ("max_disp_nan", "nan_value", {"max_disparity": float("nan")})):
        f = mk.folder_copy(fx["stereo_data"])
        np.save(f / "s1" / "bad.npy", np.zeros((3, 3), np.float32))
        m = json.loads((sd / "meta.json").read_text())
        m.update(meta)
        (f / "s1" / "meta.json").write_text(json.dumps(m))
        o = out("json")
        add(f"stereo eval:folder:{vid}", cls, "stereo eval", ["stereo", "eval", f, "--json", o], out_path=o)

    # ---- outputs: FIFO, device, a file where a folder goes, a foreign non-empty folder
    targets = {
        "plan": lambda o: ["plan", "--map", fx["map"], "--occupancy", "--start", "1,1", "--goal", "38,38", "--out", o],
        "sysid log": lambda o: ["sysid", "log", "--duration-s", "2", "--rate-hz", "100", "--out", o],
        "calibrate dlt": lambda o: ["calibrate", "dlt", fx["points"], "--out", o],
        "ugv track": lambda o: ["ugv", "track", "--path", fx["waypoints"], "--json", o],
        "render": lambda o: ["render", "lab", "--pose", "1,1,1.5,0,0,90", "--out", o],
        "disparity": lambda o: ["disparity", fx["left"], fx["right"], "--max-disp", "16", "--out", o],
        "survey": lambda o: ["survey", "--config", fx["scene_config"], "--out", o],
        "terrain": lambda o: ["terrain", "--dem", fx["dem"], "--resolution", "1", "--out", o],
        "sysid fit": lambda o: ["sysid", "fit", fx["log"], "--out", o],
    }
    for command, argv in targets.items():
        for kind in ("fifo", "devnull", "file_for_dir", "foreign_dir"):
            if kind == "file_for_dir" and command in ("sysid log", "calibrate dlt", "ugv track", "render", "disparity"):
                continue
            if kind == "foreign_dir" and command in ("sysid log", "calibrate dlt", "ugv track", "render", "disparity"):
                kind = "dir_for_file"
            p = mk.path({"sysid log": "out.csv", "calibrate dlt": "out.json", "ugv track": "out.json",
                         "render": "out.png", "disparity": "out.npy"}.get(command, "out"))
            if kind == "fifo":
                os.mkfifo(p)
            elif kind == "devnull":
                p = Path("/dev/null")
            elif kind == "file_for_dir":
                p.write_text("a file\n")
            else:
                p.mkdir()
                (p / "notes.txt").write_text("keep me\n")
            add(f"{command}:out:{kind}", "output_target", command, argv(str(p)), out_path=str(p),
                quick=(command, kind) in (("plan", "fifo"), ("sysid log", "devnull"), ("plan", "foreign_dir")))
    return cases


# ------------------------------------------------------------------ running one case


def _snapshot(p: str | None):
    """What is at ``p``: None if absent; else its type and (for files and folders) names and hashes."""
    if p is None:
        return None
    path = Path(p)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if stat.S_ISDIR(st.st_mode):
        return ("dir", sorted((q.relative_to(path).as_posix(),
                               hashlib.sha256(q.read_bytes()).hexdigest() if q.is_file() else "dir")
                              for q in path.rglob("*")))
    if stat.S_ISREG(st.st_mode):
        return ("file", hashlib.sha256(path.read_bytes()).hexdigest())
    return ("special", stat.S_IFMT(st.st_mode), st.st_rdev)


def _leftovers(p: str | None) -> list[str]:
    if p is None:
        return []
    parent = Path(p).parent
    try:
        return [q.name for q in parent.iterdir() if STAGING_TAG in q.name or TEMP_TAG in q.name]
    except OSError:
        return []


#: Sets the address-space limit, then becomes the command (same pid: wait4's rusage and signals
#: reach it). A ``preexec_fn`` would do the same between fork and exec, but that is unsafe in a
#: process with threads (the sweep's pool, a test session's other threads): the child can
#: deadlock on a lock another thread held at the fork.
_LAUNCH = ("import os, resource, sys; n = int(sys.argv[1]); "
           "resource.setrlimit(resource.RLIMIT_AS, (n, n)); os.execv(sys.argv[2], sys.argv[2:])")


def _limited(argv, mem_bytes: int) -> list[str]:
    """``argv`` run under an ``RLIMIT_AS`` of ``mem_bytes`` (see ``_LAUNCH``)."""
    return [sys.executable, "-c", _LAUNCH, str(int(mem_bytes)), *map(str, argv)]


def run_argv(argv, timeout_s: float, mem_bytes: int, cwd: Path, env=None):
    """(returncode or None on timeout, wall [s], peak RSS [MiB], stdout + stderr) of one command."""
    with tempfile.TemporaryFile() as outf:
        t0 = time.perf_counter()
        # its own session and process group: a timeout kills the command and its workers
        proc = subprocess.Popen(_limited([EXE, *argv], mem_bytes), stdin=subprocess.DEVNULL, stdout=outf,
                                stderr=subprocess.STDOUT, cwd=cwd, start_new_session=True, env=env)
        rc, ru = None, None
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                rc = os.waitstatus_to_exitcode(status)
                proc.returncode = rc
                break
            if time.perf_counter() - t0 > timeout_s:
                os.killpg(proc.pid, signal.SIGKILL)
                _, status, ru = os.wait4(proc.pid, 0)
                proc.returncode = os.waitstatus_to_exitcode(status)
                rc = None
                break
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        outf.seek(0)
        text = outf.read().decode("utf-8", "replace")
    return rc, wall, ru.ru_maxrss / 1024.0, text


def run_case(case: Case, *, timeout_s: float, mem_bytes: int, mem_limit_mb: float, cwd: Path,
             control_rc: dict) -> Outcome:
    before = _snapshot(case.out)
    rc, wall, peak, text = run_argv(case.argv, case.timeout_s or timeout_s, mem_bytes, cwd)
    after = _snapshot(case.out)
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    o = Outcome(case.id, case.cls, case.command, case.expect, rc, round(wall, 2), round(peak, 1))
    o.message = lines[-1][:300].replace(str(cwd), "$WORK") if lines else ""
    o.argv = [a.replace(str(cwd), "$WORK") for a in case.argv]
    o.hang = rc is None
    o.traceback = ("Traceback (most recent call last)" in text or (rc is not None and rc < 0)
                   or (lines[-1:] == ["Aborted!"]))
    o.over_memory = peak > mem_limit_mb or "MemoryError" in text
    if case.expect in ("error", "any"):
        o.wrong_exit_0 = rc == 0 and case.expect == "error"
        left = _leftovers(case.out)
        report = (rc == 1 and case.command in REPORTING and before is None and after is not None
                  and after[0] == "dir" and any(name == ".heteronav-output" for name, _ in after[1]))
        if report:  # a complete output that reports the failure (plan: no path; mission: a failed step)
            o.notes.append("a complete failure report was written (exit 1)")
        o.partial_output = (rc != 0 and before != after and not report) or bool(left)
        if left:
            o.notes.append(f"leftovers: {left}")
        if before != after:
            o.notes.append(f"--out changed: {str(before)[:80]} -> {str(after)[:80]}")
        errs = [ln for ln in lines if not ln.startswith(("plan:", "->", "hybrid:", "registration"))]
        o.one_line = report or (len(errs) == 1 and errs[0].startswith("error:"))
    else:
        want = control_rc.get(case.command, 0)
        if rc != want:
            o.notes.append(f"exit {rc}, the control exits {want}")
            o.wrong_exit_0 = False
            o.ok = False
    o.ok = o.ok and not (o.hang or o.traceback or o.over_memory or o.wrong_exit_0 or o.partial_output)
    if not o.ok and not o.notes:
        o.notes.append(o.message)
    return o


# ------------------------------------------------------------------ interrupts


def _tree_hashes(p: Path) -> dict:
    return {q.relative_to(p).as_posix(): hashlib.sha256(q.read_bytes()).hexdigest()
            for q in sorted(p.rglob("*")) if q.is_file()}


def interrupt_trials(argv_for, name: str, work: Path, rng: np.random.Generator, n: int, timeout_s: float,
                     mem_bytes: int, deterministic: bool) -> dict:
    """Interrupt ``heteronav`` ``n`` times at random moments; check --out is as before or complete."""
    base = work / f"interrupt_{name}"
    base.mkdir()
    ref = base / "reference"
    rc, wall, _, text = run_argv(argv_for(ref), timeout_s, mem_bytes, base)
    if rc not in (0, 1) or not ref.is_dir():  # exit 1: a complete report of a failed mission or plan
        return {"command": name, "error": f"reference run failed: {text[-300:]}"}
    ref_files = _tree_hashes(ref)
    trials = []
    for k in range(n):
        out = base / f"t{k}" / "out"
        shutil.copytree(ref, out)  # a previous output, to be replaced as a whole or kept
        (out / "previous-run.txt").write_text("the previous output\n")  # marks the previous output apart
        before = _tree_hashes(out)
        delay = float((k + rng.random()) / n * 1.15 * wall)  # stratified over the run and just after it
        sig = signal.SIGINT if rng.random() < 0.5 else signal.SIGTERM
        t0 = time.perf_counter()
        with tempfile.TemporaryFile() as outf:
            proc = subprocess.Popen(_limited([EXE, *argv_for(out)], mem_bytes), stdin=subprocess.DEVNULL,
                                    stdout=outf, stderr=subprocess.STDOUT, cwd=base, start_new_session=True)
            sent = False
            while proc.poll() is None:
                if not sent and time.perf_counter() - t0 >= delay:
                    proc.send_signal(sig)
                    sent = True
                if time.perf_counter() - t0 > timeout_s:
                    proc.kill()
                    break
                time.sleep(0.01)
            proc.wait()
            outf.seek(0)
            text = outf.read().decode("utf-8", "replace")
        files = _tree_hashes(out) if out.is_dir() else None
        left = [q.name for q in out.parent.iterdir() if STAGING_TAG in q.name or TEMP_TAG in q.name]
        as_before = files == before
        complete = files is not None and (files == ref_files if deterministic else set(files) == set(ref_files))
        trials.append({"delay_s": round(delay, 2), "signal": signal.Signals(sig).name, "sent": sent,
                       "rc": proc.returncode, "as_before": as_before, "complete": complete, "leftovers": left,
                       "traceback": "Traceback (most recent call last)" in text,
                       "message": text.strip().splitlines()[-1][:200] if text.strip() else "",
                       "ok": (as_before or complete) and not left and "Traceback (most recent call last)" not in text})
    return {"command": name, "reference_wall_s": round(wall, 1), "trials": trials,
            "ok": sum(t["ok"] for t in trials), "n": len(trials)}


# ------------------------------------------------------------------ the sweep


def sweep(work: Path, *, quick: bool, workers: int, timeout_s: float, memory_gb: float, limit_gb: float,
          rng: np.random.Generator, interrupts: int, survey: bool = True, log=print) -> dict:
    fx = build_inputs(work, rng, survey=survey and not quick)
    mk = Maker(work / "bad", rng)
    cases = build_cases(fx, mk, work / "outs")
    if quick:
        cases = [c for c in cases if c.quick]
    mem_bytes = int(limit_gb * 2**30)
    mem_limit_mb = memory_gb * 1024
    # control runs: the valid inputs work under the same limits (and give the markup cases' exit code)
    controls = {
        "plan": ["plan", "--map", fx["map"], "--occupancy", "--start", "1,1", "--goal", "38,38", "--out", work / "c_plan"],
        "calibrate dlt": ["calibrate", "dlt", fx["points"]],
        "disparity": ["disparity", fx["left"], fx["right"], "--max-disp", "16", "--out", work / "c_disp.npy"],
        "ugv track": ["ugv", "track", "--path", fx["waypoints"], "--json", work / "c_track.json"],
        "sysid fit": ["sysid", "fit", fx["log"], "--out", work / "c_fit"],
        "sfm": ["sfm", fx["sfm_images"], "--calib", fx["sfm_camera"], "--out", work / "c_sfm"],
        "terrain": ["terrain", "--dem", fx["dem"], "--resolution", "1", "--out", work / "c_terrain"],
    }
    if "survey" in fx:
        controls["stitch"] = ["stitch", fx["survey"], "--out", work / "c_stitch"]
    if quick:
        controls = {k: v for k, v in controls.items() if k in ("plan", "calibrate dlt")}
    control_out = {}
    for command, argv in controls.items():
        rc, wall, peak, text = run_argv([str(a) for a in argv], 600, mem_bytes, work)
        control_out[command] = {"rc": rc, "wall_s": round(wall, 2), "peak_rss_mb": round(peak, 1),
                                "message": text.strip().splitlines()[-1][:200] if text.strip() else ""}
        log(f"control {command}: exit {rc} in {wall:.1f} s, {peak:.0f} MiB")
    control_rc = {k: v["rc"] for k, v in control_out.items()}
    log(f"{len(cases)} cases on {workers} worker(s)")
    t0 = time.perf_counter()

    def one(c):
        return run_case(c, timeout_s=timeout_s, mem_bytes=mem_bytes, mem_limit_mb=mem_limit_mb, cwd=work,
                        control_rc=control_rc)

    outcomes: list[Outcome] = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for o in pool.map(one, cases):
            outcomes.append(o)
            if not o.ok:
                log(f"FAIL {o.id}: rc={o.rc} {'; '.join(o.notes)[:200]}")
    wall = time.perf_counter() - t0
    trials = []
    if interrupts:
        survey_argv = (["survey", "--config", str(fx["scene_config"])] if quick else ["survey", "lab"])
        trials.append(interrupt_trials(lambda out: [*survey_argv, "--out", str(out)],
                                       "survey", work, rng, interrupts, 600, mem_bytes, deterministic=True))
        if not quick:
            trials.append(interrupt_trials(lambda out: ["plan", "--map", str(fx["map"]), "--occupancy", "--start", "1,1",
                                                        "--goal", "38,38", "--planner", "prm", "--out", str(out)],
                                           "plan", work, rng, interrupts, 600, mem_bytes, deterministic=False))
            if "survey" in fx:
                scene = json.loads((fx["survey"] / "truth" / "scene.json").read_text())
                start = f"{scene['ugv']['x_m']},{scene['ugv']['y_m']}"
                goal = f"{scene['goal']['x_m']},{scene['goal']['y_m']}"
                trials.append(interrupt_trials(lambda out: ["mission", "--survey", str(fx["survey"]), "--out", str(out),
                                                            "--start-m", start, "--goal-m", goal, "--no-land"],
                                               "mission", work, rng, max(3, interrupts // 2), 900, mem_bytes,
                                               deterministic=False))
    return {"cases": outcomes, "controls": control_out, "interrupts": trials, "sweep_wall_s": wall}


def summarise(res: dict) -> dict:
    oc: list[Outcome] = res["cases"]
    classes = sorted({o.cls for o in oc})
    commands = sorted({o.command for o in oc})

    def counts(sel):
        return {"cases": len(sel), "tracebacks": sum(o.traceback for o in sel),
                "wrong_exit_0": sum(o.wrong_exit_0 for o in sel), "partial_outputs": sum(o.partial_output for o in sel),
                "hangs": sum(o.hang for o in sel), "over_memory": sum(o.over_memory for o in sel),
                "not_one_line": sum((not o.one_line) and o.expect != "ok" and o.rc not in (0, None) for o in sel),
                "failed": sum(not o.ok for o in sel),
                "peak_rss_mb": max((o.peak_rss_mb for o in sel), default=0.0)}

    return {"total": counts(oc), "by_class": {c: counts([o for o in oc if o.cls == c]) for c in classes},
            "by_command": {c: counts([o for o in oc if o.command == c]) for c in commands}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the representative subset (the test suite's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0, help="per case [s]")
    ap.add_argument("--memory-gb", type=float, default=2.0, help="largest peak RSS a case may reach")
    ap.add_argument("--limit-gb", type=float, default=2.5, help="RLIMIT_AS of every command")
    ap.add_argument("--interrupts", type=int, default=8, help="interrupt trials per command")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--no-write", action="store_true", help="do not write benchmarks/results/")
    args = ap.parse_args(argv)
    from _common import machine, write_results

    load0 = os.getloadavg()[0]
    rng = np.random.default_rng(args.seed)
    work = Path(tempfile.mkdtemp(prefix="heteronav-reliability-"))
    t0 = time.perf_counter()
    try:
        res = sweep(work, quick=args.quick, workers=args.workers, timeout_s=args.timeout, memory_gb=args.memory_gb,
                    limit_gb=args.limit_gb, rng=rng, interrupts=args.interrupts)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    total_wall = time.perf_counter() - t0
    summ = summarise(res)
    mach = machine()
    mach["load_avg_1m_at_start"] = round(load0, 2)
    mach["load_avg_1m_at_end"] = round(os.getloadavg()[0], 2)
    data = {"machine": mach, "args": vars(args), "summary": summ, "controls": res["controls"],
            "interrupts": res["interrupts"], "sweep_wall_s": round(res["sweep_wall_s"], 1),
            "total_wall_s": round(total_wall, 1), "cases": [o.__dict__ for o in res["cases"]]}
    t = summ["total"]
    print(json.dumps(t))
    for tr in res["interrupts"]:
        print(f"interrupts {tr['command']}: {tr.get('ok')}/{tr.get('n')} as before or complete {tr.get('error', '')}")
    if args.no_write:
        return 0 if t["failed"] == 0 else 1
    lines = ["# Reliability sweep (issue 16)", "",
             f"`python benchmarks/reliability_bench.py{' --quick' if args.quick else ''}`: {t['cases']} cases of bad "
             f"input over {len(summ['by_command'])} commands, each a `heteronav` subprocess with a {args.timeout:.0f} s "
             f"timeout and RLIMIT_AS = {args.limit_gb} GiB; {args.workers} at a time; seed {args.seed}. "
             f"Sweep {res['sweep_wall_s']:.0f} s, everything {total_wall:.0f} s on {mach['cpus']} CPUs, load average "
             f"{mach['load_avg_1m_at_start']} at the start and {mach['load_avg_1m_at_end']} at the end (a shared, "
             "loaded machine: the times, not the counts, depend on it).", "",
             f"**Total: {t['tracebacks']} tracebacks, {t['wrong_exit_0']} wrong exit-0 results, {t['partial_outputs']} "
             f"partial outputs, {t['hangs']} hangs, {t['over_memory']} over {args.memory_gb} GB** (largest peak RSS "
             f"{t['peak_rss_mb']:.0f} MiB); {t['not_one_line']} error messages longer than one line; "
             f"{t['failed']} failed cases.", "",
             "| class | cases | tracebacks | wrong exit 0 | partial outputs | hangs | > memory | not one line | peak RSS [MiB] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c, v in summ["by_class"].items():
        lines.append(f"| {c} | {v['cases']} | {v['tracebacks']} | {v['wrong_exit_0']} | {v['partial_outputs']} | "
                     f"{v['hangs']} | {v['over_memory']} | {v['not_one_line']} | {v['peak_rss_mb']:.0f} |")
    lines += ["", "| command | cases | failed | peak RSS [MiB] |", "|---|---|---|---|"]
    for c, v in summ["by_command"].items():
        lines.append(f"| {c} | {v['cases']} | {v['failed']} | {v['peak_rss_mb']:.0f} |")
    lines += ["", "Control runs (valid inputs, same limits):", ""]
    for c, v in res["controls"].items():
        lines.append(f"- `{c}`: exit {v['rc']}, {v['wall_s']} s, {v['peak_rss_mb']:.0f} MiB")
    lines += ["", "Interrupts (SIGINT or SIGTERM at a random moment of the run, `--out` holding a previous output):", ""]
    for tr in res["interrupts"]:
        if "error" in tr:
            lines.append(f"- `{tr['command']}`: {tr['error']}")
            continue
        n_before = sum(x["as_before"] for x in tr["trials"])
        n_complete = sum(x["complete"] and not x["as_before"] for x in tr["trials"])
        lines.append(f"- `{tr['command']}` (uninterrupted run {tr['reference_wall_s']} s): {tr['ok']}/{tr['n']} trials "
                     f"left `--out` as before ({n_before}) or complete ({n_complete}), no leftovers, no traceback")
    failed = [o for o in res["cases"] if not o.ok]
    if failed:
        lines += ["", "Failed cases:", ""]
        lines += [f"- `{o.id}` ({o.cls}): exit {o.rc}; {'; '.join(o.notes)[:240]}" for o in failed]
    lines += ["", "Classes: damaged_file (empty, random bytes, truncated, bit flips, missing), special_file (a FIFO "
              "or a folder given as an input file), nan_value, out_of_range, non_positive_height, wrong_shape, "
              "resource (small files or values that ask for huge allocations or loops), path_escape (names in "
              "telemetry.csv, rig.json, meta.json leaving their folder), output_target (a FIFO, /dev/null, a file "
              "or a foreign folder as --out), markup (Rich markup in a path: must succeed).", ""]
    name = "reliability_quick" if args.quick else "reliability"
    write_results(name, data, "\n".join(lines) + "\n")
    return 0 if t["failed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
