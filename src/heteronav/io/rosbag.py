"""ROS 1 / ROS 2 bags -> a survey folder (the ``ros`` extra: rosbags, pure Python).

Reads, through ``rosbags.highlevel.AnyReader`` (ROS 1 ``.bag`` files and ROS 2 bag folders):

=======================  ==================================================  ==========================
survey folder            bag topic (message type)                            conversion
=======================  ==================================================  ==========================
images/frame_NNNN.png    ``sensor_msgs/Image`` (rgb8, bgr8, mono8, rgba8,    RGB PNG
                         bgra8) or ``sensor_msgs/CompressedImage`` (JPEG,
                         PNG)
telemetry.csv x, y, z    ``nav_msgs/Odometry`` ``pose.pose.position`` or     metres, the pose frame (a
                         ``geometry_msgs/PoseStamped`` ``pose.position``     REP-103 ENU world)
telemetry.csv roll,      the same message's orientation quaternion           Z-Y-X Euler of the FLU body
pitch, yaw               (body to world, REP-103 FLU body)                   (``docs/conventions.md``)
telemetry.csv t_s        the image's ``header.stamp``                        seconds since the first
                                                                             kept image
camera.json              ``sensor_msgs/CameraInfo``: width, height, K, D     the first message; D as
                         (plumb_bob)                                         (k1, k2, p1, p2, k3)
=======================  ==================================================  ==========================

**Matching by time stamp**: each image is paired with the pose whose ``header.stamp`` is nearest
to the image's; the image is kept only if they differ by at most ``tolerance_s`` (default
0.02 s, a frame at 50 Hz), else it is dropped and counted. The pose's position is taken as the
camera's (the telemetry convention: camera position, body attitude; a camera offset from the body
origin is not applied). Topics are found by message type when not named; more than one candidate
of a kind is an error naming the option to choose with.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.camera import Camera
from heteronav.geometry.rotations import rpy_from_rotation
from heteronav.io.atomic import atomic_dir, ensure_output_dir, write_image, write_json, write_text
from heteronav.io.telemetry import Telemetry, telemetry_csv
from heteronav.progress import ProgressHook

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
CAMERA_TYPES = ("sensor_msgs/msg/CameraInfo",)
#: Largest image-to-pose stamp difference accepted [s].
DEFAULT_TOLERANCE_S = 0.02


@dataclass(frozen=True)
class BagImport:
    """What :func:`import_bag` wrote: topics used, frames kept and dropped."""

    out_dir: Path
    image_topic: str
    pose_topic: str
    camera_topic: str
    frames: int
    dropped: int
    tolerance_s: float

    def to_dict(self) -> dict:
        return {"image_topic": self.image_topic, "pose_topic": self.pose_topic, "camera_topic": self.camera_topic,
                "frames": self.frames, "dropped_unmatched": self.dropped, "tolerance_s": self.tolerance_s}


def _require_rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingExtraError("rosbags", "ros") from None
    return AnyReader, Stores, get_typestore


def _pick(connections, types, given: str | None, option: str) -> str:
    topics = sorted({c.topic for c in connections if c.msgtype in types})
    if given is not None:
        if given not in {c.topic for c in connections}:
            raise InputError(f"{option}: no topic {given!r} in the bag (has {', '.join(sorted({c.topic for c in connections}))})")
        kind = next(c.msgtype for c in connections if c.topic == given)
        if kind not in types:
            raise InputError(f"{option}: topic {given!r} is {kind}, expected one of {', '.join(types)}")
        return given
    if not topics:
        raise InputError(f"{option}: the bag has no topic of type {' or '.join(types)}")
    if len(topics) > 1:
        raise InputError(f"{option}: several candidate topics ({', '.join(topics)}); name one")
    return topics[0]


def _stamp_s(header) -> float:
    """``header.stamp`` [s] (rosbags gives ROS 1 times the ROS 2 fields sec, nanosec too)."""
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def decode_image(msg, msgtype: str, size_wh: tuple[int, int]) -> np.ndarray:
    """A ROS image message -> (H, W, 3) uint8 RGB, checked against the camera's ``size_wh`` first.

    A compressed image's size is read from its header (Pillow, lazily) and a raw image's from its
    message fields, before any pixel is decoded or copied, so a frame that disagrees with the camera
    info (or a decompression bomb) is refused without allocating it.

    Raises
    ------
    InputError
        On a size other than the camera's, an unsupported encoding, a short buffer, or undecodable
        compressed data.
    """
    import cv2

    w_cam, h_cam = size_wh
    if msgtype.endswith("CompressedImage"):
        data = bytes(msg.data)
        try:
            import io

            from PIL import Image

            with Image.open(io.BytesIO(data)) as im:
                w, h = im.size
        except Exception:  # noqa: BLE001 - an unknown or hostile header is refused below
            raise InputError(f"--image-topic: cannot read a CompressedImage header ({msg.format!r})") from None
        if (w, h) != (w_cam, h_cam):
            raise InputError(f"--image-topic: a {w}x{h} image, the camera info says {w_cam}x{h_cam}")
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"--image-topic: cannot decode a CompressedImage ({msg.format!r})")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    enc = msg.encoding.lower()
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}.get(enc)
    if channels is None:
        raise InputError(f"--image-topic: unsupported image encoding {msg.encoding!r} (rgb8, bgr8, mono8, rgba8, bgra8)")
    if (int(msg.width), int(msg.height)) != (w_cam, h_cam):
        raise InputError(f"--image-topic: a {msg.width}x{msg.height} image, the camera info says {w_cam}x{h_cam}")
    if msg.step < msg.width * channels or len(msg.data) < msg.height * msg.step:
        raise InputError(f"--image-topic: an image's buffer ({len(msg.data)} bytes, step {msg.step}) is shorter than "
                         f"{msg.width}x{msg.height} {msg.encoding} needs")
    buf = np.frombuffer(bytes(msg.data), np.uint8)[:msg.height * msg.step].reshape(msg.height, msg.step)
    buf = buf[:, :msg.width * channels]
    img = buf.reshape(msg.height, msg.width, channels)
    if enc == "mono8":
        return np.repeat(img, 3, axis=2).copy()
    if enc.startswith("bgr"):
        return img[:, :, 2::-1].copy()
    return img[:, :, :3].copy()


def _quat_rpy(q) -> tuple[float, float, float]:
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise InputError("--pose-topic: a pose has a zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return rpy_from_rotation(R)


def import_bag(bag_path, out_dir, *, image_topic: str | None = None, pose_topic: str | None = None,
               camera_topic: str | None = None, tolerance_s: float = DEFAULT_TOLERANCE_S,
               progress: ProgressHook | None = None) -> BagImport:
    """Write a survey folder (``images/``, ``telemetry.csv``, ``camera.json``, ``bag.json``) from a bag.

    Parameters
    ----------
    bag_path : path
        A ROS 1 ``.bag`` file or a ROS 2 bag folder.
    out_dir : path
        Written atomically.
    image_topic, pose_topic, camera_topic : str, optional
        Topics to use; found by type when omitted.
    tolerance_s : float
        Largest |image stamp - pose stamp| [s] for a match.
    progress : ProgressHook, optional

    Raises
    ------
    InputError
        Missing bag, missing or ambiguous topics, no camera info, no image matched.
    MissingExtraError
        Without rosbags (the ``ros`` extra).
    """
    AnyReader, Stores, get_typestore = _require_rosbags()
    p = Path(bag_path)
    if not p.exists():
        raise InputError(f"bag: no such file or folder {str(p)!r}")
    if not (np.isfinite(tolerance_s) and tolerance_s >= 0):
        raise InputError(f"--tolerance: expected a non-negative number of seconds, got {tolerance_s}")
    ensure_output_dir(out_dir, "--out")  # before the bag is read
    try:
        reader_cm = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader = reader_cm.__enter__()
    except Exception as exc:  # rosbags' AnyReaderError and friends
        raise InputError(f"bag: cannot open {p.name} as a ROS bag ({exc})") from None
    try:
        conns = reader.connections
        it = _pick(conns, IMAGE_TYPES, image_topic, "--image-topic")
        pt = _pick(conns, POSE_TYPES, pose_topic, "--pose-topic")
        ct = _pick(conns, CAMERA_TYPES, camera_topic, "--camera-topic")
        by_topic = {t: [c for c in conns if c.topic == t] for t in (it, pt, ct)}
        poses_t, poses = [], []
        for c, _, raw in reader.messages(connections=by_topic[pt]):
            m = reader.deserialize(raw, c.msgtype)
            pose = m.pose.pose if c.msgtype.endswith("Odometry") else m.pose
            poses_t.append(_stamp_s(m.header))
            poses.append((pose.position.x, pose.position.y, pose.position.z, *_quat_rpy(pose.orientation)))
        if not poses:
            raise InputError(f"--pose-topic: topic {pt!r} has no messages")
        camera = None
        for c, _, raw in reader.messages(connections=by_topic[ct]):
            m = reader.deserialize(raw, c.msgtype)
            k = m.k if hasattr(m, "k") else m.K  # ROS 2 names them k, d; ROS 1 K, D
            d = list(m.d if hasattr(m, "d") else m.D)
            dist = d[:5] + [0.0] * max(0, 5 - len(d))
            camera = Camera(int(m.width), int(m.height), np.asarray(k, float).reshape(3, 3), np.asarray(dist, float))
            break
        if camera is None:
            raise InputError(f"--camera-topic: topic {ct!r} has no messages")
        order = np.argsort(poses_t, kind="stable")
        pt_arr, pv = np.asarray(poses_t)[order], np.asarray(poses)[order]
        total = sum(c.msgcount for c in by_topic[it])
        records, dropped, t0 = [], 0, None
        with atomic_dir(out_dir, "--out") as stage:
            for k, (c, _, raw) in enumerate(reader.messages(connections=by_topic[it])):
                m = reader.deserialize(raw, c.msgtype)
                ts = _stamp_s(m.header)
                j = int(np.searchsorted(pt_arr, ts))
                cand = [i for i in (j - 1, j) if 0 <= i < len(pt_arr)]
                best = min(cand, key=lambda i: abs(pt_arr[i] - ts))
                if abs(pt_arr[best] - ts) > tolerance_s:
                    dropped += 1
                    continue
                img = decode_image(m, c.msgtype, (camera.width, camera.height))
                t0 = ts if t0 is None else t0
                name = f"frame_{len(records):04d}.png"
                write_image(stage / "images" / name, img)
                x, y, z, r, pi, ya = pv[best]
                records.append(Telemetry(ts - t0, x, y, z, r, pi, ya, name))
                if progress:
                    progress(k + 1, total, "import bag")
            if not records:
                raise InputError(f"--tolerance: no image of {it!r} has a pose within {tolerance_s:g} s")
            write_text(stage / "telemetry.csv", telemetry_csv(records))
            write_json(stage / "camera.json", camera.to_dict())
            result = BagImport(Path(out_dir), it, pt, ct, len(records), dropped, tolerance_s)
            write_json(stage / "bag.json", {"bag": str(p), **result.to_dict(), "t0_stamp_s": t0})
    finally:
        reader_cm.__exit__(None, None, None)
    return result
