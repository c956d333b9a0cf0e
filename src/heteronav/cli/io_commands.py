"""Data import commands: ``import-bag`` (ROS 1/2 bag -> survey folder)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar


@app.command("import-bag")
@cli_errors
def import_bag_command(
    bag: Path = typer.Argument(..., help="ROS 1 .bag file or ROS 2 bag folder."),
    out: Path = typer.Option(..., "--out", help="Survey folder to write (images/, telemetry.csv, camera.json)."),
    image_topic: Optional[str] = typer.Option(None, "--image-topic", help="sensor_msgs/Image or CompressedImage topic (default: the only one)."),
    pose_topic: Optional[str] = typer.Option(None, "--pose-topic", help="nav_msgs/Odometry or geometry_msgs/PoseStamped topic."),
    camera_topic: Optional[str] = typer.Option(None, "--camera-topic", help="sensor_msgs/CameraInfo topic."),
    tolerance: float = typer.Option(0.02, "--tolerance", help="Largest image-to-pose time stamp difference [s]."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
) -> None:
    """Turn a ROS bag's images, poses and camera info into a survey folder."""
    from heteronav.io.rosbag import import_bag

    with progress_bar() as hook:
        res = import_bag(bag, out, image_topic=image_topic, pose_topic=pose_topic, camera_topic=camera_topic,
                         tolerance_s=tolerance, progress=hook)
    console.print(f"import-bag: {res.frames} frames from {res.image_topic} with poses from {res.pose_topic} "
                  f"(within {res.tolerance_s:g} s; {res.dropped} unmatched dropped) -> {res.out_dir}")
