"""MAVLink rover link benchmark: mission upload under packet loss, drive to the goal, link latency.

Against the rover emulator (heteronav.links.rover_sim) on loopback:

1. Upload of a 50-waypoint path (the lab scene's planned path, resampled) with 10 % packet loss in
   each direction, 20 seeded runs (target: all accepted; the read-back must equal the upload),
   beside the same upload without loss.
2. Drive: the same path in AUTO and in GUIDED over the link, and in process with the UGV simulator
   (tracking control, same pre-rotation): final distance to the goal centre against the goal's
   radius (the in-process mission's tolerance).
3. Latency: round trip of COMMAND_LONG -> COMMAND_ACK over loopback (median, 95th percentile).

Writes benchmarks/results/links_rover.{json,md}. Runs in about a minute.
Usage: python benchmarks/links_rover_bench.py
"""

from __future__ import annotations

import time

import numpy as np
from _common import machine, write_results

from heteronav.io.exchange import Home
from heteronav.links.mavlink import MavlinkLink, drive_over_mavlink, mission_items
from heteronav.links.rover_sim import RoverEmulator, RoverFaults, RoverSimConfig
from heteronav.planning import WorldXY, plan
from heteronav.planning.gridmap import GridMap
from heteronav.sim.scenes import load_scene
from heteronav.vehicles.trajectory import SpeedLimits, time_parameterise
from heteronav.vehicles.ugv_control import TrackingGains
from heteronav.vehicles.ugv_sim import UgvSimConfig, simulate_ugv

HOST = "127.0.0.1"
RUNS = 20
WAYPOINTS = 50
LOSS = 0.10
SPEED = 0.3
#: Waypoint acceptance radius [m]: below the lab goal's 5 cm radius (ArduPilot stops at the first point within it).
ACCEPT_M = 0.02
HOME = Home()


def lab_path(scene) -> np.ndarray:
    u, g = scene.truth.ugv, scene.truth.goal
    radius = 0.5 * float(np.hypot(u.spec.length_m, u.spec.width_m))
    gm = GridMap.from_terrain(scene.truth.terrain).inflate(radius)
    res = plan(gm, WorldXY(u.x_m, u.y_m), WorldXY(g.x_m, g.y_m), planner="thetastar")
    xy = res.xy_m
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    t = np.linspace(0.0, s[-1], WAYPOINTS)
    return np.c_[np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])]


def emulator(scene, faults=RoverFaults(), rng=None, time_scale=20.0):
    u = scene.truth.ugv
    cfg = RoverSimConfig(home=HOME, start_pose=(u.x_m, u.y_m, u.yaw_rad), speed_m_s=SPEED, time_scale=time_scale,
                         protocol_timeout_s=0.1)
    return RoverEmulator(f"udpin:{HOST}:0", cfg, faults=faults, rng=rng).start()


def upload_runs(scene, xy, loss, runs):
    items = mission_items(xy, HOME, ACCEPT_M)
    rows = []
    for seed in range(runs):
        emu = emulator(scene, RoverFaults(loss=loss), rng=seed)
        try:
            with MavlinkLink(f"udpout:{HOST}:{emu.port}", timeout_s=0.1, retries=5) as lk:
                lk.connect()
                try:
                    st = lk.upload_mission(items)
                    ok, err = True, None
                except Exception as exc:  # noqa: BLE001 - a failed run is a result here
                    st, ok, err = None, False, str(exc)
            same = ok and len(emu.mission) == len(items) and all(a.same_as(b) for a, b in zip(emu.mission, items))
            rows.append({"seed": seed, "accepted": bool(same), "error": err,
                         "retries": None if st is None else st.retries, "messages_sent": None if st is None else st.sent,
                         "elapsed_s": None if st is None else st.elapsed_s})
        finally:
            emu.stop()
    return rows


def in_process_drive(scene, xy):
    from heteronav.geometry import wrap_angle
    from heteronav.vehicles.ugv import unicycle_step

    u = scene.truth.ugv
    traj = time_parameterise(xy, SpeedLimits(v_max_m_s=SPEED))
    pose = np.array([u.x_m, u.y_m, u.yaw_rad])
    dt = 1 / 50
    for _ in range(2000):
        err = wrap_angle(traj.heading_rad[0] - pose[2])
        if abs(err) < np.deg2rad(3.0):
            break
        pose = unicycle_step(pose, 0.0, np.sign(err) * min(1.0, abs(err) / dt), dt)
    run = simulate_ugv(traj, TrackingGains(), config=UgvSimConfig(rate_hz=50.0), initial_pose=pose)
    return run.pose[-1]


def latency(scene, n=50):
    emu = emulator(scene, time_scale=1.0)
    try:
        with MavlinkLink(f"udpout:{HOST}:{emu.port}", timeout_s=0.5) as lk:
            lk.connect()
            lk.set_mode("HOLD")  # warm-up
            rtt = []
            for _ in range(n):
                t0 = time.perf_counter()
                lk.set_mode("HOLD")
                rtt.append(time.perf_counter() - t0)
    finally:
        emu.stop()
    return np.array(rtt)


def main() -> int:
    info = machine()
    scene = load_scene("lab")
    goal = scene.truth.goal
    xy = lab_path(scene)
    t0 = time.perf_counter()
    lossy = upload_runs(scene, xy, LOSS, RUNS)
    clean = upload_runs(scene, xy, 0.0, 3)
    drives = {}
    for mode in ("auto", "guided"):
        emu = emulator(scene)
        try:
            r = drive_over_mavlink(f"udpout:{HOST}:{emu.port}", xy, HOME, mode=mode, speed_m_s=SPEED,
                                   acceptance_radius_m=ACCEPT_M, timeout_s=0.1, drive_timeout_s=120.0)
            true_final = emu.pose[:2].copy()
        finally:
            emu.stop()
        d = float(np.hypot(*(true_final - [goal.x_m, goal.y_m])))
        drives[mode] = {"goal_distance_m": d, "reached_goal": d <= goal.radius_m, "wall_s": r.elapsed_s,
                        "reported_goal_error_m": r.goal_error_m, "items_reached": len(r.reached)}
    fin = in_process_drive(scene, xy)
    d = float(np.hypot(*(fin[:2] - [goal.x_m, goal.y_m])))
    drives["in_process"] = {"goal_distance_m": d, "reached_goal": d <= goal.radius_m}
    rtt = latency(scene)
    accepted = sum(r["accepted"] for r in lossy)
    data = {"machine": info, "waypoints": WAYPOINTS, "loss_each_way": LOSS, "runs": RUNS, "accepted": accepted,
            "lossy_uploads": lossy, "clean_uploads": clean, "goal_radius_m": goal.radius_m, "drives": drives,
            "command_rtt_ms": {"median": 1e3 * float(np.median(rtt)), "p95": 1e3 * float(np.percentile(rtt, 95)),
                               "n": len(rtt)}, "total_s": time.perf_counter() - t0}
    el = [r["elapsed_s"] for r in lossy if r["elapsed_s"] is not None]
    rt = [r["retries"] for r in lossy if r["retries"] is not None]
    md = [
        "# MAVLink rover link (benchmarks/links_rover_bench.py)", "",
        f"Measured on a shared, loaded 2-core machine (load {info['load_avg_1m_at_start']} at start); rerun on a "
        "quiet one for final wall times. Loopback only.", "",
        f"## Upload: {WAYPOINTS} waypoints + home, {100 * LOSS:.0f} % loss each way, timeout 0.1 s, 5 retries", "",
        f"- accepted (read back identical): **{accepted} / {RUNS}** seeded runs",
        f"- retries per upload: median {np.median(rt):.0f}, max {max(rt) if rt else '-'}",
        f"- upload time: median {np.median(el):.2f} s, max {max(el):.2f} s",
        f"- without loss (3 runs): median {np.median([r['elapsed_s'] for r in clean]):.3f} s, "
        f"retries {[r['retries'] for r in clean]}", "",
        f"## Drive to the goal (goal radius {goal.radius_m:.2f} m, speed {SPEED} m/s)", "",
        "| drive | distance to goal centre [m] | within goal radius | wall [s] |", "|---|---|---|---|"]
    for k, v in drives.items():
        md.append(f"| {k} | {v['goal_distance_m']:.3f} | {v['reached_goal']} | {v.get('wall_s', float('nan')):.1f} |")
    md += ["", "## Latency", "",
           f"COMMAND_LONG -> COMMAND_ACK round trip over loopback: median {data['command_rtt_ms']['median']:.2f} ms, "
           f"95th percentile {data['command_rtt_ms']['p95']:.2f} ms ({len(rtt)} commands).", "",
           f"Total {data['total_s']:.1f} s.", ""]
    write_results("links_rover", data, "\n".join(md))
    print("\n".join(md))
    return 0 if accepted == RUNS and all(v["reached_goal"] for v in drives.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
