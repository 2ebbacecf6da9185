"""RViz markers of a ranking, like the paper's figures: a pink sphere at the human grasp, a
yellow sphere at the CoG, candidate squares coloured by cost (green = cheap, red = expensive,
grey = dropped) and axes at the best grasp."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.loadshare import Ranking
from loadshare_ros.nodes.conversions import pose_from_arrays

PINK = ColorRGBA(r=1.0, g=0.4, b=0.7, a=0.9)
YELLOW = ColorRGBA(r=1.0, g=0.9, b=0.0, a=0.9)
GREY = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.5)
AXIS_COLOURS = (ColorRGBA(r=1.0, a=1.0), ColorRGBA(g=1.0, a=1.0), ColorRGBA(b=1.0, a=1.0))
NS = "loadshare_ranking"


def cost_colour(t: float) -> ColorRGBA:
    """Green (t = 0, cheapest) through yellow to red (t = 1, most expensive)."""
    return ColorRGBA(r=float(min(1.0, 2 * t)), g=float(min(1.0, 2 * (1 - t))), b=0.1, a=0.9)


def _marker(header, mid: int, mtype: int, colour: ColorRGBA, scale: tuple[float, float, float]) -> Marker:
    m = Marker(header=header, ns=NS, id=mid, type=mtype, action=Marker.ADD, color=colour)
    m.scale = Vector3(x=scale[0], y=scale[1], z=scale[2])
    m.lifetime = Duration()  # forever: the ranking stays until replaced
    m.pose.orientation.w = 1.0
    return m


def ranking_markers(
    header,
    human: np.ndarray,
    cog: np.ndarray,
    cand_pos: np.ndarray,
    cand_quat: np.ndarray,
    ranking: Ranking,
    clearance: float,
) -> MarkerArray:
    """The MarkerArray of one ranking (positions in the header frame [m])."""
    out = MarkerArray()
    clear = Marker(header=header, ns=NS, action=Marker.DELETEALL)
    out.markers.append(clear)
    sphere = _marker(header, 0, Marker.SPHERE, PINK, (0.05, 0.05, 0.05))
    sphere.pose = pose_from_arrays(human, (0, 0, 0, 1))
    out.markers.append(sphere)
    if clearance > 0:
        zone = _marker(header, 1, Marker.SPHERE, ColorRGBA(r=1.0, g=0.4, b=0.7, a=0.15), (2 * clearance,) * 3)
        zone.pose = sphere.pose
        out.markers.append(zone)
    centre = _marker(header, 2, Marker.SPHERE, YELLOW, (0.04, 0.04, 0.04))
    centre.pose = pose_from_arrays(cog, (0, 0, 0, 1))
    out.markers.append(centre)

    rank_of = np.full(len(cand_pos), -1)
    rank_of[ranking.order] = np.arange(len(ranking.order))
    span = max(1, len(ranking.order) - 1)
    for i, (p, q) in enumerate(zip(cand_pos, cand_quat)):
        colour = GREY if rank_of[i] < 0 else cost_colour(rank_of[i] / span)
        square = _marker(header, 100 + i, Marker.CUBE, colour, (0.03, 0.03, 0.004))
        square.pose = pose_from_arrays(p, q)
        out.markers.append(square)
    if len(ranking.order):
        best = ranking.order[0]
        axes = quat_to_matrix(cand_quat[best])
        for k in range(3):
            arrow = _marker(header, 10 + k, Marker.ARROW, AXIS_COLOURS[k], (0.008, 0.016, 0.02))
            tip = cand_pos[best] + 0.1 * axes[:, k]
            arrow.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in (cand_pos[best], tip)]
            out.markers.append(arrow)
        text = _marker(
            header, 20, Marker.TEXT_VIEW_FACING, ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0), (0.0, 0.0, 0.04)
        )
        text.pose = pose_from_arrays(cand_pos[best] + np.array([0.0, -0.08, 0.0]), (0, 0, 0, 1))
        text.text = (
            f"best #{best}: cost {ranking.costs[best]:.3g}, robot share {ranking.robot_share[best]:.0%}"
        )
        out.markers.append(text)
    return out
