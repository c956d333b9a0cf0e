"""ROS 2 bags written by rosbags' own writer round-trip into a survey folder (heteronav.io.rosbag)."""

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.geometry.rotations import rotation_from_rpy
from heteronav.io.atomic import read_image
from heteronav.io.telemetry import read_telemetry_csv

pytest.importorskip("rosbags", reason="the ros extra (rosbags) is not installed")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from heteronav.io.rosbag import import_bag  # noqa: E402

TS2 = get_typestore(Stores.ROS2_HUMBLE)
TS1 = get_typestore(Stores.ROS1_NOETIC)
W, H = 32, 24


def pose_msg(T, xyz, rpy):
    qx, qy, qz, qw = Rotation.from_matrix(rotation_from_rpy(*rpy)).as_quat()
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))


def make_bag(path, rng, compressed=False, odometry=True, pose_offset_s=0.004, n=6, ros1=False):
    """Images at 10 Hz, poses at 50 Hz shifted by pose_offset_s, one CameraInfo; returns the truth.

    Written with rosbags' own writers: ROS 2 (sqlite3, version 9) or ROS 1 (``.bag``)."""
    rng = np.random.default_rng(rng)
    TS = TS1 if ros1 else TS2
    T = TS.types

    def header(t_s, frame="map"):
        sec = int(np.floor(t_s))
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t_s - sec) * 1e9)))
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame) if ros1 else \
            T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def serialize(msg, msgtype):
        return TS.serialize_ros1(msg, msgtype) if ros1 else TS.serialize_cdr(msg, msgtype)

    cam_fields = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
    images = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    t_img = 100.0 + 0.1 * np.arange(n)
    t_pose = 100.0 + pose_offset_s + 0.02 * np.arange(5 * n + 5)
    xyz = np.column_stack([t_pose, 2 * t_pose, np.full_like(t_pose, 30.0)])
    rpy = np.column_stack([0.02 * np.sin(t_pose), -0.03 * np.cos(t_pose), 0.5 + 0.1 * t_pose - 10])
    K = np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]])
    with (Writer1(path) if ros1 else Writer(path, version=9)) as w:
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        ci = w.add_connection("/cam/image", img_type, typestore=TS)
        pose_type = "nav_msgs/msg/Odometry" if odometry else "geometry_msgs/msg/PoseStamped"
        cp = w.add_connection("/odom", pose_type, typestore=TS)
        cc = w.add_connection("/cam/info", "sensor_msgs/msg/CameraInfo", typestore=TS)
        arrays = (np.array([0.1, -0.01, 0.001, 0.002, 0.0]), K.ravel(), np.eye(3).ravel(), np.c_[K, np.zeros(3)].ravel())
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(t_img[0]), height=H, width=W, distortion_model="plumb_bob", binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **dict(zip(cam_fields, arrays)))
        w.write(cc, int(t_img[0] * 1e9), serialize(info, cc.msgtype))
        for t, p, a in zip(t_pose, xyz, rpy):
            if odometry:
                cov = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose_msg(T, p, a), covariance=np.zeros(36))
                tw = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                       angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36))
                m = T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base_link", pose=cov, twist=tw)
            else:
                m = T["geometry_msgs/msg/PoseStamped"](header=header(t), pose=pose_msg(T, p, a))
            w.write(cp, int(t * 1e9), serialize(m, cp.msgtype))
        for t, img in zip(t_img, images):
            if compressed:
                ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
                m = T["sensor_msgs/msg/CompressedImage"](header=header(t), format="png", data=np.frombuffer(png, np.uint8))
            else:
                m = T["sensor_msgs/msg/Image"](header=header(t), height=H, width=W, encoding="rgb8", is_bigendian=0,
                                               step=3 * W, data=img.ravel())
            w.write(ci, int(t * 1e9), serialize(m, ci.msgtype))
    return {"images": images, "t_img": t_img, "t_pose": t_pose, "xyz": xyz, "rpy": rpy, "K": K}


@pytest.mark.parametrize("compressed,odometry,ros1", [(False, True, False), (True, False, False), (False, False, True)])
def test_bag_round_trips_into_a_survey_folder(tmp_path, compressed, odometry, ros1):
    bag = tmp_path / ("flight.bag" if ros1 else "bag")
    truth = make_bag(bag, rng=1, compressed=compressed, odometry=odometry, ros1=ros1)
    res = import_bag(bag, tmp_path / "survey")
    assert res.frames == len(truth["images"]) and res.dropped == 0
    recs = read_telemetry_csv(tmp_path / "survey" / "telemetry.csv")
    cam = json.loads((tmp_path / "survey" / "camera.json").read_text())
    np.testing.assert_allclose(cam["K"], truth["K"])
    assert cam["width"] == W and cam["height"] == H and cam["dist"][0] == pytest.approx(0.1)
    # The folder is one the mission reads (heteronav layout).
    from heteronav.io.survey_folder import read_survey_folder

    sf = read_survey_folder(tmp_path / "survey", check_overlap=False)
    assert len(sf.telemetry) == len(recs) and sf.cameras[0].width == W
    for k, r in enumerate(recs):
        np.testing.assert_array_equal(read_image(tmp_path / "survey" / "images" / r.image), truth["images"][k])
        j = int(np.argmin(np.abs(truth["t_pose"] - truth["t_img"][k])))  # the nearest pose, 4 ms away
        assert r.t_s == pytest.approx(truth["t_img"][k] - truth["t_img"][0], abs=1e-4)
        np.testing.assert_allclose([r.x_m, r.y_m, r.z_m], truth["xyz"][j], atol=1e-5)
        want = truth["rpy"][j]
        got = np.array([r.roll_rad, r.pitch_rad, r.yaw_rad])
        np.testing.assert_allclose(np.angle(np.exp(1j * (got - want))), 0, atol=1e-6)


def test_unmatched_images_are_dropped_and_errors_name_the_option(tmp_path):
    make_bag(tmp_path / "bag", rng=2, pose_offset_s=0.011)
    # Poses 11 ms away from every image: kept at 20 ms tolerance, all dropped at 5 ms.
    assert import_bag(tmp_path / "bag", tmp_path / "a").frames == 6
    with pytest.raises(InputError, match="^--tolerance: no image"):
        import_bag(tmp_path / "bag", tmp_path / "b", tolerance_s=0.005)
    with pytest.raises(InputError, match="^--pose-topic: no topic '/nope'"):
        import_bag(tmp_path / "bag", tmp_path / "c", pose_topic="/nope")
    with pytest.raises(InputError, match="^--image-topic: topic '/odom' is nav_msgs/msg/Odometry"):
        import_bag(tmp_path / "bag", tmp_path / "d", image_topic="/odom")
    r = CliRunner().invoke(app, ["import-bag", str(tmp_path / "missing"), "--out", str(tmp_path / "e")])
    assert r.exit_code == 2 and "bag: no such file" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["import-bag", str(tmp_path / "bag"), "--out", str(tmp_path / "f")])
    assert r.exit_code == 0 and "6 frames" in r.output, r.output


def test_images_are_checked_against_the_camera_before_decoding():
    import types

    from heteronav.io.rosbag import decode_image

    raw = types.SimpleNamespace(encoding="bgr8", width=4, height=3, step=12, data=np.arange(36, dtype=np.uint8))
    rgb = decode_image(raw, "sensor_msgs/msg/Image", (4, 3))
    np.testing.assert_array_equal(rgb[..., ::-1].ravel(), raw.data)  # bgr8 -> RGB
    with pytest.raises(InputError, match="^--image-topic: a 4x3 image, the camera info says 8x6"):
        decode_image(raw, "sensor_msgs/msg/Image", (8, 6))
    short = types.SimpleNamespace(**{**raw.__dict__, "data": raw.data[:20]})
    with pytest.raises(InputError, match="^--image-topic: an image's buffer"):
        decode_image(short, "sensor_msgs/msg/Image", (4, 3))
    # A PNG that declares 30000 x 30000 px is refused from its header, not decoded.
    ok, png = cv2.imencode(".png", np.zeros((2, 2, 3), np.uint8))
    bomb = bytearray(png.tobytes())
    bomb[16:24] = (30000).to_bytes(4, "big") * 2
    comp = types.SimpleNamespace(format="png", data=np.frombuffer(bytes(bomb), np.uint8))
    with pytest.raises(InputError, match="^--image-topic: (a 30000x30000 image|cannot read a CompressedImage header)"):
        decode_image(comp, "sensor_msgs/msg/CompressedImage", (32, 24))
