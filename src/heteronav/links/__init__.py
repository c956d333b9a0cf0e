"""Links to real robots, each with an emulator peer that the simulator stands behind.

- :mod:`~heteronav.links.tello`: DJI Tello SDK 2.0/3.0 client (UDP text commands, state, H.264 video).
- :mod:`~heteronav.links.tello_sim`: a Tello emulator serving the simulator's quadrotor and camera.
- :mod:`~heteronav.links.video`: H.264 encode/decode of camera frames (PyAV, the ``robots`` extra).
- :mod:`~heteronav.links.mavlink`: MAVLink ground-station side for an ArduPilot rover (pymavlink):
  mission upload/download, AUTO and GUIDED driving, :func:`~heteronav.links.mavlink.drive_over_mavlink`.
- :mod:`~heteronav.links.rover_sim`: an ArduPilot-rover emulator driving the UGV simulator.
- :mod:`~heteronav.links.tello_landing`: the vision landing loop flown through the Tello client.

Design and fault handling: ``docs/links.md``. Nothing here has a default remote address: every
host or connection string is an argument.
"""

from heteronav.links.errors import LinkError, check_host

__all__ = ["LinkError", "check_host"]
