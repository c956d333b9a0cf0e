"""Image-based planner (written next)."""
from heteronav.planning._raw import Raw


def plan_image(gmap, start, goal, *, image=None, disparity=None) -> Raw:
    raise NotImplementedError
