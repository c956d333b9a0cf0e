"""UGV kinematics, trajectory time-parameterisation, controllers and simulation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.vehicles.trajectory import SpeedLimits, figure_eight_path, resample_path, time_parameterise
from heteronav.vehicles.ugv import (
    DiffDriveParams, apply_drive, saturate_wheel_speeds, twist_from_wheel_speeds, unicycle_step,
    wheel_speeds_from_twist,
)
from heteronav.vehicles.ugv_control import (
    ParkingGains, PolarParkingGains, PurePursuitParams, TrackingGains, parking_control, polar_parking_control,
    pure_pursuit_control,
    robot_frame_error, tracking_control,
)
from heteronav.vehicles.ugv_sim import RunStatus, UgvSimConfig, simulate_parking, simulate_ugv, tracking_metrics

speeds = st.floats(-5.0, 5.0, allow_nan=False)


# --- kinematics -------------------------------------------------------------------------------

@given(v=speeds, w=speeds, r=st.floats(0.01, 0.5), L=st.floats(0.05, 2.0))
def test_wheel_twist_round_trip(v, w, r, L):
    p = DiffDriveParams(wheel_radius_m=r, track_width_m=L)
    wl, wr = wheel_speeds_from_twist(v, w, p)
    v2, w2 = twist_from_wheel_speeds(wl, wr, p)
    assert v2 == pytest.approx(v, abs=1e-9) and w2 == pytest.approx(w, abs=1e-9)


def test_twist_matches_eq_2_8_by_hand():
    p = DiffDriveParams(wheel_radius_m=0.1, track_width_m=0.4)
    v, w = twist_from_wheel_speeds(2.0, 4.0, p)
    assert v == pytest.approx(0.1 * 3.0) and w == pytest.approx(0.1 * 2.0 / 0.4)


def test_kinematics_errors():
    with pytest.raises(InputError, match="wheel_radius_m"):
        DiffDriveParams(wheel_radius_m=0.0)
    with pytest.raises(InputError, match="slip_fraction"):
        DiffDriveParams(slip_fraction=1.0)
    with pytest.raises(InputError, match="right_rad_s"):
        twist_from_wheel_speeds([1.0, 2.0], [1.0], DiffDriveParams())
    with pytest.raises(InputError, match="omega_rad_s"):
        wheel_speeds_from_twist([1.0, 2.0], [1.0], DiffDriveParams())


@given(v=speeds, w=speeds)
def test_saturation_keeps_curvature_and_limit(v, w):
    p = DiffDriveParams(max_wheel_speed_rad_s=5.0)
    wl, wr = saturate_wheel_speeds(*wheel_speeds_from_twist(v, w, p), p)
    assert max(abs(wl), abs(wr)) <= 5.0 + 1e-9
    v2, w2 = twist_from_wheel_speeds(wl, wr, p)
    assert v2 * w == pytest.approx(w2 * v, abs=1e-9)  # same curvature (or both zero)


def test_slip_scales_twist():
    v, w = apply_drive(0.2, 0.5, DiffDriveParams(slip_fraction=0.1))
    assert v == pytest.approx(0.18) and w == pytest.approx(0.45)


@given(v=st.floats(-1, 1), w=st.floats(-3, 3), dt=st.floats(0.001, 2.0))
@settings(max_examples=50)
def test_unicycle_step_is_exact_arc(v, w, dt):
    # Against fine Euler integration of eq. 2.9.
    n = 4000
    p = np.zeros(3)
    for _ in range(n):
        p = p + np.array([v * np.cos(p[2]), v * np.sin(p[2]), w]) * dt / n
    assert np.allclose(unicycle_step([0, 0, 0], v, w, dt), p, atol=2e-3 * max(1.0, abs(v) * dt))


def test_unicycle_circle_returns_home():
    p = np.array([0.0, 0.0, 0.0])
    for _ in range(100):
        p = unicycle_step(p, 0.5, 2 * np.pi / 10, 0.1)
    assert np.allclose(p[:2], 0.0, atol=1e-12) and p[2] == pytest.approx(2 * np.pi)


# --- trajectory --------------------------------------------------------------------------------

def test_trajectory_straight_line_trapezoid():
    lim = SpeedLimits(v_max_m_s=0.5, a_max_m_s2=0.5)
    traj = time_parameterise([[0.0, 0.0], [2.0, 0.0]], lim)
    # Analytic: 1 s up to 0.5 m/s (0.25 m), 3 s cruise (1.5 m), 1 s down.
    assert traj.duration_s == pytest.approx(5.0, rel=1e-3)
    assert traj.length_m == pytest.approx(2.0)
    assert traj.v_m_s[0] == 0 and traj.v_m_s[-1] == 0 and traj.v_m_s.max() == pytest.approx(0.5)
    assert np.allclose(traj.heading_rad, 0.0) and np.allclose(traj.omega_rad_s, 0.0)


def test_trajectory_respects_limits_on_figure_eight():
    lim = SpeedLimits(v_max_m_s=0.3, a_max_m_s2=0.4, omega_max_rad_s=1.0, a_lat_max_m_s2=0.2)
    traj = time_parameterise(figure_eight_path(), lim)
    dv_dt = np.diff(traj.v_m_s) / np.diff(traj.t_s)
    assert np.all(traj.v_m_s <= 0.3 + 1e-9)
    assert np.all(np.abs(dv_dt) <= 0.4 * 1.01)
    assert np.all(np.abs(traj.omega_rad_s) <= 1.0 + 1e-6)
    assert np.all(np.diff(traj.t_s) > 0)
    # Arc length matches the polyline.
    pts = figure_eight_path()
    assert traj.length_m == pytest.approx(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def test_trajectory_circle_curvature():
    R = 0.8
    u = np.linspace(0, np.pi, 400)
    traj = time_parameterise(np.column_stack([R * np.cos(u), R * np.sin(u)]), SpeedLimits(v_max_m_s=0.2))
    mid = slice(len(traj.t_s) // 4, 3 * len(traj.t_s) // 4)
    assert np.allclose(traj.omega_rad_s[mid] / traj.v_m_s[mid], 1 / R, rtol=0.02)


def test_trajectory_sample_and_errors():
    traj = time_parameterise([[0.0, 0.0], [1.0, 0.0]])
    ref = traj.sample(traj.duration_s + 5)
    assert ref[:2] == pytest.approx([1.0, 0.0]) and ref[3] == 0.0
    assert traj.sample(-1.0)[0] == 0.0
    with pytest.raises(InputError, match="path_xy_m"):
        time_parameterise([[0.0, 0.0]])
    with pytest.raises(InputError, match="path_xy_m"):
        time_parameterise([[0.0, 0.0], [np.nan, 1.0]])
    with pytest.raises(InputError, match="v_max_m_s"):
        SpeedLimits(v_max_m_s=-1)
    with pytest.raises(InputError, match="n_points"):
        figure_eight_path(n_points=3)


def test_resample_keeps_vertices():
    pts = resample_path([[0, 0], [1, 0], [1, 1]], 0.3)
    assert any(np.allclose(p, [1, 0]) for p in pts)
    assert np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1)) <= 0.3 + 1e-12


# --- controllers -------------------------------------------------------------------------------

@given(x=st.floats(-1, 1), y=st.floats(-1, 1), th=st.floats(-3, 3))
def test_robot_frame_error_preserves_norm(x, y, th):
    e = robot_frame_error([x, y, th], [0.0, 0.0, th])
    assert np.hypot(e[0], e[1]) == pytest.approx(np.hypot(x, y), abs=1e-12)


@pytest.mark.parametrize("ky", [1.0, 40.0])
def test_tracking_control_lyapunov_decreases(ky):
    """V = (e1^2 + e2^2)/2 + e3^2/(2 ky) has dV/dt = -k1 e1^2 - (k2/ky) e3^2 under eq. 2.14 (ky = 1: the thesis)."""
    gains = TrackingGains(1.5, 3.0, ky)
    rng = np.random.default_rng(1)
    for _ in range(50):
        ref = np.r_[rng.normal(size=2), rng.uniform(-3, 3), rng.uniform(0.1, 0.5), rng.uniform(-1, 1)]
        pose = ref[:3] + rng.normal(scale=[0.2, 0.2, 0.5])
        dt = 1e-6
        e = robot_frame_error(pose, ref)
        v, w = tracking_control(pose, ref, gains)
        pose2 = unicycle_step(pose, v, w, dt)
        ref2 = np.r_[unicycle_step(ref[:3], ref[3], ref[4], dt), ref[3:]]
        e2 = robot_frame_error(pose2, ref2)
        V = lambda err: 0.5 * (err[0] ** 2 + err[1] ** 2) + 0.5 * err[2] ** 2 / ky  # noqa: E731
        dV = (V(e2) - V(e)) / dt
        assert dV == pytest.approx(-gains.k1_per_s * e[0] ** 2 - gains.k2_per_s / ky * e[2] ** 2, rel=1e-3, abs=1e-5)


def test_critically_damped_lateral_gain_removes_a_sideways_offset_quickly():
    """From a 5 cm sideways offset on a straight line at 0.3 m/s: with the thesis's unit lateral gain
    the offset is still most of the way there after 4 s; critically damped it is under 5 %."""
    from heteronav.vehicles.ugv_control import critically_damped_lateral_gain

    def offset_after(gains, t_end=4.0, dt=1e-3):
        pose, v_ref = np.array([0.0, 0.05, 0.0]), 0.3
        for k in range(int(t_end / dt)):
            ref = np.array([v_ref * k * dt, 0.0, 0.0, v_ref, 0.0])
            pose = unicycle_step(pose, *tracking_control(pose, ref, gains), dt)
        return abs(pose[1])

    ky = critically_damped_lateral_gain(4.0, 0.3)
    assert ky == pytest.approx(16 / (4 * 0.09))
    assert offset_after(TrackingGains(2.0, 4.0)) > 0.04
    assert offset_after(TrackingGains(2.0, 4.0, ky)) < 0.05 * 0.05


def test_tracking_control_errors():
    with pytest.raises(InputError, match="reference"):
        tracking_control([0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="k1_per_s"):
        TrackingGains(k1_per_s=0)
    with pytest.raises(InputError, match="k_lateral_per_m2"):
        TrackingGains(k_lateral_per_m2=-1.0)


def test_parking_straight_ahead_is_exponential():
    # On the goal's axis and aligned: e2 = e3 = 0, so e1(t) = e1(0) exp(-k1 t).
    gains = ParkingGains(k1_per_s=0.5, k2_per_s=1.0)
    run = simulate_parking([0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], gains, duration_s=4.0, rate_hz=1000.0)
    assert run.pose[-1, 0] == pytest.approx(-np.exp(-0.5 * 4.0), rel=1e-3)
    assert np.allclose(run.pose[:, 1:], 0.0)


def test_parking_control_smoke_and_errors():
    v, w = parking_control([0.0, 0.5, 0.0], [0.0, 0.0, 0.0], np.pi / 2)
    assert v == pytest.approx(0.0) and w == pytest.approx(0.25)
    with pytest.raises(InputError, match="goal_pose"):
        parking_control([0, 0, 0], [0, 0], 0.0)


def test_pure_pursuit_points_at_path():
    path = np.column_stack([np.linspace(0, 2, 201), np.zeros(201)])
    s = path[:, 0].copy()
    v, w, i = pure_pursuit_control([0.5, 0.1, 0.0], path, s, np.full(201, 0.3), 0, PurePursuitParams(0.2))
    assert v == pytest.approx(0.3) and w < 0 and i == 50  # left of the path: turn right
    with pytest.raises(InputError, match="lookahead_m"):
        PurePursuitParams(lookahead_m=0)


# --- simulation --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fig8():
    return time_parameterise(figure_eight_path(), SpeedLimits(v_max_m_s=0.3))


@pytest.mark.parametrize("controller", [TrackingGains(), PurePursuitParams()])
def test_ideal_tracking_under_2cm(fig8, controller):
    m = tracking_metrics(simulate_ugv(fig8, controller), fig8)
    assert m.status is RunStatus.OK and m.progress_fraction > 0.99
    assert m.rms_cross_track_m < 0.02 and m.final_error_m < 0.02
    assert m.as_dict()["progress_fraction"] == m.progress_fraction


def test_tracking_recovers_from_offset(fig8):
    run = simulate_ugv(fig8, TrackingGains(), initial_pose=[0.0, 0.1, 0.3])
    m = tracking_metrics(run, fig8)
    assert m.status is RunStatus.OK and m.final_error_m < 0.02 and m.progress_fraction > 0.99


@pytest.mark.parametrize("controller", [TrackingGains(), PurePursuitParams()])
@pytest.mark.parametrize("how", ["frozen wheels", "endless delay"])
def test_robot_that_cannot_move_is_incomplete(fig8, controller, how):
    # The figure of eight is closed and fits inside the divergence radius: a robot parked at the
    # start is never "diverged", is at the path's end point, and sees zero cross-track error. Only
    # the progress along the path tells it apart from a perfect run.
    if how == "frozen wheels":
        run = simulate_ugv(fig8, controller, params=DiffDriveParams(max_wheel_speed_rad_s=1e-9))
    else:
        run = simulate_ugv(fig8, controller, config=UgvSimConfig(delay_s=1e9))
    assert run.status is RunStatus.OK
    m = tracking_metrics(run, fig8)
    assert m.status is RunStatus.INCOMPLETE and m.progress_fraction < 0.05
    assert m.as_dict()["status"] == "incomplete"


def test_degradations_increase_error(fig8):
    ideal = tracking_metrics(simulate_ugv(fig8), fig8).rms_cross_track_m
    slip = tracking_metrics(simulate_ugv(fig8, params=DiffDriveParams(slip_fraction=0.1)), fig8).rms_cross_track_m
    delay = tracking_metrics(simulate_ugv(fig8, config=UgvSimConfig(delay_s=0.1)), fig8).rms_cross_track_m
    assert slip > ideal and delay > ideal


def test_noise_is_reproducible_by_seed(fig8):
    cfg = UgvSimConfig(pose_noise_m=0.01, heading_noise_rad=np.radians(1.0))
    a = simulate_ugv(fig8, config=cfg, rng=3).pose
    b = simulate_ugv(fig8, config=cfg, rng=3).pose
    c = simulate_ugv(fig8, config=cfg, rng=4).pose
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_divergence_is_a_status(fig8):
    # Wheels that can barely turn cannot follow the reference: the run reports it.
    run = simulate_ugv(fig8, params=DiffDriveParams(max_wheel_speed_rad_s=0.5), config=UgvSimConfig(divergence_m=0.2))
    assert run.status is RunStatus.DIVERGED and len(run.t_s) < 2000


def test_simulate_errors(fig8):
    with pytest.raises(InputError, match="controller"):
        simulate_ugv(fig8, controller="pid")
    with pytest.raises(InputError, match="rate_hz"):
        UgvSimConfig(rate_hz=0)
    with pytest.raises(InputError, match="initial_pose"):
        simulate_ugv(fig8, initial_pose=[0, 0])


# --- parking: eq. 2.15 against the polar-coordinate law ---------------------------------------------

def test_thesis_parking_law_converges_only_as_t_to_minus_quarter():
    # Sideways 0.4 m offset: the lateral error decays algebraically, e2 ~ t^(-1/4) (averaged
    # de2/dt ~ -c e2^5), so no (k1, k2) reaches the goal in 60 s.
    for k1, k2 in [(0.5, 1.0), (2.0, 1.0), (0.5, 4.0)]:
        run = simulate_parking([0.0, 0.0, 0.0], [0.0, 0.4, 0.0], ParkingGains(k1, k2), duration_s=60.0, rate_hz=20.0)
        assert np.hypot(*run.pose[-1, :2]) > 0.3, (k1, k2)
    run = simulate_parking([0.0, 0.0, 0.0], [0.0, 0.4, 0.0], ParkingGains(), duration_s=3000.0, rate_hz=20.0)
    d = np.hypot(run.pose[:, 0], run.pose[:, 1])
    # Log-log slope of the (period-averaged) distance between 300 s and 3000 s.
    late = [np.mean(d[(run.t_s > t0) & (run.t_s < t0 + 2 * np.pi)]) for t0 in (300.0, 3000.0 - 2 * np.pi)]
    slope = np.log(late[1] / late[0]) / np.log(3000.0 / 300.0)
    assert -0.3 < slope < -0.2
    assert d[-1] < d[0]  # it does converge, just slowly


@settings(max_examples=25, deadline=None)
@given(r=st.floats(0.05, 2.0), bearing=st.floats(-np.pi, np.pi), heading=st.floats(-np.pi, np.pi),
       goal_heading=st.floats(-np.pi, np.pi))
def test_polar_parking_reaches_goal_pose_from_any_start(r, bearing, heading, goal_heading):
    goal = np.array([0.3, -0.2, goal_heading])
    start = [goal[0] + r * np.cos(bearing), goal[1] + r * np.sin(bearing), heading]
    run = simulate_parking(goal, start, PolarParkingGains(), duration_s=60.0, rate_hz=50.0)
    assert np.hypot(*(run.pose[-1, :2] - goal[:2])) < 0.01
    assert abs(robot_frame_error(run.pose[-1], goal)[2]) < np.radians(1.0)


def test_polar_parking_sideways_and_errors():
    run = simulate_parking([0.0, 0.0, 0.0], [0.0, 0.4, 0.0], PolarParkingGains(), duration_s=60.0)
    assert np.hypot(*run.pose[-1, :2]) < 1e-3 and abs(run.pose[-1, 2]) < 1e-3
    v, w = polar_parking_control([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # goal straight behind: reverse
    assert v == pytest.approx(-0.5) and w == pytest.approx(0.0)
    with pytest.raises(InputError, match="k_beta_per_s"):
        PolarParkingGains(k_beta_per_s=0.1)
    with pytest.raises(InputError, match="k_alpha_per_s"):
        PolarParkingGains(k_rho_per_s=1.0, k_alpha_per_s=0.5)


# --- ugv track --path CSV ----------------------------------------------------------------------

@pytest.mark.parametrize("name, body, needle", [
    ("nan", "x_m,y_m\n0,0\nnan,1\n2,2\n", "NaN or infinite coordinate in waypoint 2"),
    ("header_only", "x_m,y_m\n", "no waypoints after the header row"),
    ("three_columns", "x_m,y_m\n0,0,0\n1,0,0\n", "expected shape (N, 2)"),
    ("one_point", "x_m,y_m\n0,0\n", "at least 2 distinct waypoints"),
])
def test_ugv_track_bad_path_csv_names_the_option_and_file(tmp_path, name, body, needle):
    import warnings

    from typer.testing import CliRunner

    from heteronav.cli import app

    csv = tmp_path / f"{name}.csv"
    csv.write_text(body)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "input contained no data" must not leak
        r = CliRunner().invoke(app, ["ugv", "track", "--path", str(csv), "--json", str(tmp_path / "u.json")])
    assert r.exit_code == 2, r.output
    out = " ".join(r.output.split())  # rich may wrap long lines
    assert out.startswith(f"error: --path: {str(csv)!r}:") and needle in out, r.output
    assert "path_xy_m" not in out and "Warning" not in out and "Traceback" not in out
    assert not (tmp_path / "u.json").exists()


def test_ugv_track_reads_a_path_csv(tmp_path):
    import json

    from typer.testing import CliRunner

    from heteronav.cli import app

    csv = tmp_path / "l.csv"
    csv.write_text("x_m,y_m\n0,0\n1,0\n1,1\n")
    r = CliRunner().invoke(app, ["ugv", "track", "--path", str(csv), "--json", str(tmp_path / "u.json")])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "u.json").read_text())
    assert m["status"] == "ok" and m["progress_fraction"] > 0.99
