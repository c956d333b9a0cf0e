"""Tello link benchmark: command latency, and the landing over the link beside the in-process one.

Against the Tello emulator on loopback. (1) Round trip of ``command`` -> ``ok`` (median, 95th
percentile). (2) Seeded landings drawn as ``heteronav.mission.landing.trials`` draws them (UGV path,
start 1.5 m up within 0.5 m, heading), flown in process (``simulate_landing``) and over the link
(emulator in lockstep, H.264 frames, rc set points, ``land_over_tello``) at the same settings:
the lab scene, 320 x 240 camera at 15 frames/s, battery 19 %, 20 s limit. Per step, the wall time
from an rc command to the next decoded frame and state is the link's latency; in simulated time the
link adds a hold of one frame period (1/15 s) on the command.

Writes benchmarks/results/links_tello.{json,md} (a parked UGV) or links_tello_ugv<V>.{json,md},
after every trial. Rendering full frames dominates (0.1-0.4 s per frame on the shared machine), so
the default is 3 trials; ``--trials 20`` for the issue's 20 (about 10 minutes for a parked UGV
on a quiet machine, more for a moving one).
Usage: python benchmarks/links_tello_bench.py [--trials N] [--speed V]
"""

from __future__ import annotations

import argparse
import math
import socket
import time

import numpy as np
from _common import machine, write_results

from heteronav.links.tello import TelloClient
from heteronav.links.tello_landing import land_over_tello
from heteronav.links.tello_sim import TelloEmulator, TelloSimConfig
from heteronav.mission.landing import LandingConfig, simulate_landing
from heteronav.mission.landing.measurement import LandingCameraConfig
from heteronav.mission.landing.trials import START_HEIGHT_M, START_OFFSET_M
from heteronav.mission.landing.world import hazard_clearance_m, random_ugv_motion, skip_map
from heteronav.sim.scenes import load_scene

HOST = "127.0.0.1"
SEED = 2026
FPS = 15.0
MAX_TIME_S = 20.0


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    p = s.getsockname()[1]
    s.close()
    return p


def command_latency(scene, n=50):
    sport = free_port()
    emu = TelloEmulator(scene, HOST, 0, sport, 0, TelloSimConfig()).start()
    try:
        with TelloClient(HOST, emu.port, state_port=sport, video_port=None, local_host=HOST, min_interval_s=0.0,
                         timeout_s=1.0) as c:
            c.connect()
            rtt = []
            for _ in range(n):
                t0 = time.perf_counter()
                c.send("command")
                rtt.append(time.perf_counter() - t0)
    finally:
        emu.stop()
    return np.array(rtt)


def draw(scene, gen, speed, clearance):
    motion = random_ugv_motion(scene, "straight", speed, MAX_TIME_S, gen, clearance)
    p0 = motion.pose[0]
    r = START_OFFSET_M * math.sqrt(gen.uniform())
    a = gen.uniform(-math.pi, math.pi)
    xy = p0[:2] + r * np.array([math.cos(a), math.sin(a)])
    rr, cc = scene.grid.clamped_index(xy)
    z0 = float(np.nan_to_num(scene.truth.terrain.elevation[rr[0], cc[0]]))
    yaw = gen.uniform(-math.pi, math.pi)
    return motion, np.array([xy[0], xy[1], z0 + START_HEIGHT_M]), yaw


def over_link(scene, motion, start, yaw, seed, cfg):
    vport, sport = free_port(), free_port()
    emu = TelloEmulator(scene, HOST, 0, sport, vport,
                        TelloSimConfig(start_xyz=tuple(start), start_yaw_rad=yaw, lockstep=True, video_fps=FPS,
                                       battery_start=19), rng=seed, ugv_motion=motion)
    t0 = time.perf_counter()
    with TelloClient(HOST, emu.port, state_port=sport, video_port=vport, local_host=HOST, timeout_s=5.0,
                     retries=2) as c:
        emu.start()
        try:
            c.connect()
            c.streamon()
            res = land_over_tello(c, scene.truth.ugv.spec, cfg, lockstep=True)
        finally:
            emu.stop()
    td = emu.touchdown or {"status": "timeout", "success": False, "error_m": math.nan, "time_s": res.time_s}
    return {**td, "ended": res.ended, "frames": res.frames, "detections": res.detections,
            "step_wall_ms_median": 1e3 * float(np.median(res.step_wall_s)), "wall_s": time.perf_counter() - t0,
            "final_distance_m": float(np.hypot(*(emu.x[:2] - emu.ugv_pose[:2]))),
            "states": {s: res.states.count(s) for s in set(res.states)}}


def report(info, args, rtt, rows) -> None:
    def stats(key):
        ok = [r[key] for r in rows if r[key]["success"]]
        e = [r["error_m"] for r in ok]
        return {"success_rate": len(ok) / len(rows), "median_error_m": float(np.median(e)) if e else None}

    data = {"machine": info, "trials_planned": args.trials, "trials": len(rows), "ugv_speed_m_s": args.speed, "fps": FPS,
            "command_rtt_ms": {"median": 1e3 * float(np.median(rtt)), "p95": 1e3 * float(np.percentile(rtt, 95))},
            "in_process": stats("in_process"), "link": stats("link"), "per_trial": rows}
    steps = [r["link"]["step_wall_ms_median"] for r in rows]
    fmt = (lambda v: "-" if v is None else f"{100 * v:.1f} cm")
    md = ["# Tello link (benchmarks/links_tello_bench.py)", "",
          f"Measured on a shared, loaded 2-core machine (load {info['load_avg_1m_at_start']} at start). Loopback only.",
          "", f"- `command` -> `ok` round trip: median {data['command_rtt_ms']['median']:.2f} ms, "
          f"95th percentile {data['command_rtt_ms']['p95']:.2f} ms (50 commands).",
          f"- lockstep step over the link (rc -> emulator step + render + H.264 -> decoded frame and state): "
          f"median {np.median(steps):.0f} ms wall per frame; in simulated time the link holds each command for "
          f"one frame period ({1e3 / FPS:.0f} ms).", "",
          f"## Landings: {len(rows)} of {args.trials} seeded trials done, UGV {args.speed} m/s straight, {FPS:g} frames/s, limit "
          f"{MAX_TIME_S:g} s", "", "| | success | median error |", "|---|---|---|",
          f"| in process | {100 * data['in_process']['success_rate']:.0f} % | {fmt(data['in_process']['median_error_m'])} |",
          f"| over the link | {100 * data['link']['success_rate']:.0f} % | {fmt(data['link']['median_error_m'])} |", "",
          "| trial | in process | link | link ended | link states (frames) | link final distance |",
          "|---|---|---|---|---|---|"]
    for r in rows:
        ip, lk = r["in_process"], r["link"]
        md.append(f"| {r['trial']} | {ip['status']} {fmt(ip['error_m'] if ip['success'] else None)} | {lk['status']} "
                  f"{fmt(lk['error_m'] if lk['success'] else None)} | "
                  f"{lk['ended']} | {lk['states']} | {100 * lk['final_distance_m']:.1f} cm |")
    md.append("")
    name = "links_tello" if args.speed == 0 else f"links_tello_ugv{args.speed:g}"
    write_results(name, data, "\n".join(md))
    print("\n".join(md[-len(rows) - 1:]))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--speed", type=float, default=0.0)
    args = ap.parse_args()
    info = machine()
    scene = load_scene("lab")
    cfg = LandingConfig(camera=LandingCameraConfig(frame_rate_hz=FPS), max_time_s=MAX_TIME_S)
    rtt = command_latency(scene)
    clearance = hazard_clearance_m(scene)
    skip = skip_map(scene, ground_only=True)
    rows = []
    for i, gen in enumerate(np.random.default_rng(SEED).spawn(args.trials)):
        motion, start, yaw = draw(scene, gen, args.speed, clearance)
        inproc = simulate_landing(scene, motion, start, gen, cfg, yaw, skip=skip)
        link = over_link(scene, motion, start, yaw, SEED + i, cfg)
        rows.append({"trial": i, "in_process": {"status": inproc.status.value, "success": inproc.success,
                                                "error_m": inproc.error_m, "time_s": inproc.time_s},
                     "link": link})
        print(i, rows[-1]["in_process"]["status"], link["status"], link["ended"], flush=True)
        report(info, args, rtt, rows)  # after every trial, so a stopped run keeps what it measured

    return 0


if __name__ == "__main__":
    raise SystemExit(main())
