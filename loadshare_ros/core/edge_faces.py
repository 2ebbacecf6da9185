"""The thin faces along the borders of a large face, for the pre-planner (``core.grasps``).

A table top's or a seat's 2-3 cm edge holds two or three rows of voxels that RANSAC
(``core.faces``) cannot fit well; it is read instead from the points just behind each border of
the top (``edge_faces``): its thickness is what the hand closes across. A round top's rim is
read the same way along chords tangent to its circle (``rim_faces``). A border whose side the
camera cannot see (the far side of a top seen from above) has the top's own points but nothing
behind them: its edge gets the thickness measured on the sides it can see (``_unseen_edges``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from loadshare_ros.core.faces import Face
from loadshare_ros.core.frames import cross

if TYPE_CHECKING:  # grasps imports this module
    from loadshare_ros.core.grasps import PrePlannerConfig

SLOT = 0.02  # [m] along a border: the thickness is read per slot
ROUND_RESIDUAL = 0.03  # RMS of a round border's hull perimeter off its circle, times the radius
ROUND_SAMPLES = 64  # points along the hull's perimeter that the circle is fitted to
ROUND_COVER = 0.6  # share of them on the circle (within 3 ROUND_RESIDUAL) for a round border
ROUND_REFITS = 3  # fits, each to the last one's inliers
TOP_COSINE = np.cos(np.radians(30.0))  # a face whose normal is within 30 deg of up looks up
UNSEEN_FILL = 0.9  # a guessed edge needs the face's points along nearly all of its border
# An edge may turn this much [rad] from its face's border: the calipers set a long top's sides
# up to a degree off (1 cm at the end of a 1.4 m bench), and its edge's own points show where.
MAX_TURN = np.radians(3.0)
TURN_ERRORS = 3.0  # ...when the turn stands out of its fit's noise by this many standard errors


def same_place(f: Face, g: Face, distance: float, angle: float = 30.0) -> bool:
    """Two faces facing the same way (within ``angle`` degrees) with centres within their thickness."""
    return (
        np.dot(f.normal, g.normal) > np.cos(np.radians(angle))
        and np.linalg.norm(f.centre - g.centre) < max(f.lengths[1], g.lengths[1]) / 2 + 2 * distance
    )


class Border(NamedTuple):
    """One border of a face, as ``_edge`` reads it.

    Attributes:
        face: the large face.
        band: indices of the points near the border, on and behind the face.
        slot: (len(band),) their ``SLOT``-long slots along it (>= 0).
        depth: (N,) every point's depth behind the face [m].
        beyond: (N,) every point's distance beyond the border, along ``normal`` [m].
        point: (3,) the border's midpoint [m]; normal: its outward direction (in the face's
            plane); along: (3,) its direction; length: its length [m].
        slots: how many slots the border has (None: up to the last one with a point).
        seen: the index of the first mirrored image among the points (``face.mirror_hidden``)
            when the face looks up, else None: its own points then show where its hidden
            borders are (``_edge``).
    """

    face: Face
    band: np.ndarray
    slot: np.ndarray
    depth: np.ndarray
    beyond: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    along: np.ndarray
    length: float
    slots: int | None = None
    seen: int | None = None

    def slot_count(self) -> int:
        return self.slots or int(self.slot.max()) + 1


def edge_faces(
    face: Face,
    loc: np.ndarray,
    known: list[Face],
    thin: float,
    config: PrePlannerConfig,
    up: np.ndarray,
    seen: int | None = None,
) -> list[Face]:
    """Thin faces along the sides of a face, from the points just behind its borders.

    A table top's 2-3 cm edge holds only two or three rows of voxels: too few for a plane of its
    own, or taken by the top's band. Its thickness is read instead from the points within a band
    of the top's border that lie behind the top: per 2 cm slot along the border the deepest
    point still attached to the face (``_attached_depth``: a crate's far wall, seen across the
    open crate behind its near wall's rim, is not the rim), and the median over the slots (so
    that a leg flush with the edge does not count).
    A side gives a face when that thickness is at most ``thin``, the slots along the side are
    filled (``face.min_fill``) and no face is already there. A round face's border is a circle
    (``rim_faces``), not the sides of its rectangle.

    Args:
        up: (3,) the support's unit normal: with ``face.hidden_edges`` only a face that looks up
            (a top, a seat) gets edges along the borders it hides (``_unseen_edges``); a wall's
            hidden border is no edge.
        seen: how many of the points the camera saw (the rest: mirror images of the hidden
            side); None when all of them.
    Returns:
        The new faces (``indices``: the band's points down to the thickness, so they are not
        obstacles of the edge's own grasps).
    """
    c, d = config, config.face_plane_distance
    depth = -loc[2]
    reach = (depth >= -d) & (depth <= c.gripper_max_opening)  # the face and behind it
    circle = round_border(loc, d)
    looks_up = abs(float(face.normal @ up)) >= TOP_COSINE
    top = c.face_hidden_edges and looks_up
    seen = seen if looks_up else None
    if circle is not None:
        return rim_faces(face, loc, reach, circle, known, thin, config, top, seen)
    found: list[Face] = []
    unseen: list[Border] | None = [] if top else None
    for b in (0, 1):  # the sides at +-lengths[b]/2 along axes[b] run along axes[a]
        a = 1 - b
        along = np.abs(loc[a]) <= face.lengths[a] / 2
        for sign in (-1.0, 1.0):
            beyond = sign * loc[b] - face.lengths[b] / 2
            band = np.flatnonzero(reach & along & (np.abs(beyond) <= 2 * d))
            normal = sign * face.axes[b]
            border = face.centre + normal * face.lengths[b] / 2
            slot = np.floor((loc[a, band] + face.lengths[a] / 2) / SLOT).astype(np.int64)
            side = Border(
                face, band, slot, depth, beyond, border, normal, face.axes[a], face.lengths[a], seen=seen
            )
            _add(side, _edge(side, thin, c), found, known, unseen, c)
    return found + _unseen_edges(found, unseen, known, c)


def round_border(loc: np.ndarray, distance: float) -> tuple[np.ndarray, float] | None:
    """The circle of a round face's border: (centre (2,) along the face's axes, radius) [m], or
    None when the border is not a circle.

    The circle is fitted (algebraically, Kasa) to points spread evenly along the perimeter of
    the convex hull of the points within ``distance`` of the face's plane (far off, depth steps
    split a round top into several faces), then refitted to those near it: a disk's stay within
    ``ROUND_RESIDUAL`` of it, but for a chord where something cut the view (``ROUND_COVER``);
    a rectangle's sides and corners stray by about a tenth of its size.

    Args:
        loc: (3, N) the object's points in the face's frame (``Face.local_rows``).
    """
    uv = loc[:2, np.abs(loc[2]) <= distance].T
    if len(uv) < 8:
        return None
    try:
        hull = uv[ConvexHull(uv).vertices]
    except QhullError:
        return None
    ring = np.vstack([hull, hull[:1]])
    run = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))]
    at = np.linspace(0.0, run[-1], ROUND_SAMPLES, endpoint=False)
    border = np.column_stack([np.interp(at, run, ring[:, 0]), np.interp(at, run, ring[:, 1])])
    inliers = np.ones(len(border), dtype=bool)
    for _ in range(ROUND_REFITS):  # a chord that a nearer part or the view cuts off lies inside
        centre, radius = _circle(border[inliers])
        residual = np.linalg.norm(border - centre, axis=1) - radius
        inliers = np.abs(residual) <= 3 * ROUND_RESIDUAL * radius
        if np.count_nonzero(inliers) < ROUND_COVER * len(border):
            return None
    if np.sqrt(np.mean(residual[inliers] ** 2)) > ROUND_RESIDUAL * radius:
        return None
    return centre, radius


def _circle(p: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares circle through 2-D points (Kasa): (centre (2,), radius)."""
    # |p|^2 = 2 p . c + (r^2 - |c|^2): linear in c and the constant
    a = np.column_stack([2.0 * p, np.ones(len(p))])
    sol = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)[0]
    return sol[:2], float(np.sqrt(max(sol[2] + sol[:2] @ sol[:2], 0.0)))


def rim_faces(
    face: Face,
    loc: np.ndarray,
    reach: np.ndarray,
    circle: tuple[np.ndarray, float],
    known: list[Face],
    thin: float,
    config: PrePlannerConfig,
    top: bool,
    seen: int | None = None,
) -> list[Face]:
    """Thin faces along a round face's rim (a round table's edge): one per chord a palm wide,
    tangent to the circle, its thickness read as ``edge_faces`` reads a straight edge's.

    Args:
        reach: (N,) the points of the face and behind it, within the hand's reach.
        circle: the border's circle (``round_border``).
        top: the face looks up: the chords it hides get edges too (``_unseen_edges``).
        seen: as in ``edge_faces``.
    """
    c, d = config, config.face_plane_distance
    centre, radius = circle
    u, v = loc[0] - centre[0], loc[1] - centre[1]
    beyond = np.hypot(u, v) - radius
    band = np.flatnonzero(reach & (np.abs(beyond) <= 2 * d))
    arc = (np.arctan2(v[band], u[band]) + np.pi) * radius  # [m] along the rim
    slot = np.floor(arc / SLOT).astype(np.int64)
    per_chord = max(1, round(c.gripper_palm_width / SLOT))
    chords = int(np.floor(2 * np.pi * radius / (per_chord * SLOT)))
    length = 2 * radius * np.sin(per_chord * SLOT / radius / 2)  # of a chord
    depth = -loc[2]
    origin = face.centre + centre @ face.axes
    found: list[Face] = []
    unseen: list[Border] | None = [] if top else None
    for k in range(chords):
        mine = (slot >= k * per_chord) & (slot < (k + 1) * per_chord)
        angle = (k + 0.5) * per_chord * SLOT / radius - np.pi
        normal = np.cos(angle) * face.axes[0] + np.sin(angle) * face.axes[1]
        slots = slot[mine] - k * per_chord
        rim, tangent = origin + radius * normal, cross(face.normal, normal)
        chord = Border(face, band[mine], slots, depth, beyond, rim, normal, tangent, length, per_chord, seen)
        _add(chord, _edge(chord, thin, c), found, known, unseen, c)
    return found + _unseen_edges(found, unseen, known, c)


def _add(
    border: Border,
    edge: Face | None,
    found: list[Face],
    known: list[Face],
    unseen: list[Border] | None,
    config: PrePlannerConfig,
) -> None:
    """Keep a new edge, or the border for ``_unseen_edges`` (unless None) when it has the
    face's points and none behind them."""
    d = config.face_plane_distance
    if edge is not None:
        if not any(same_place(edge, f, d) for f in known + found):
            found.append(edge)
        return
    if unseen is None or not len(border.band):
        return
    # Along most of the border, nothing deeper than the face's own noise (the least thickness
    # an edge is measured with) and nothing past it (a coplanar patch of the same top goes
    # on); a seen side's points reach into the slots at its corners.
    noise = border.face.noise(d)
    band = border.band
    there = np.unique(border.slot[(border.depth[band] > noise) | (border.beyond[band] > noise)])
    if len(there) < (1.0 - config.face_min_fill) * border.slot_count():
        unseen.append(border)


def _unseen_edges(
    found: list[Face], unseen: list[Border] | None, known: list[Face], config: PrePlannerConfig
) -> list[Face]:
    """Edges along the borders the camera sees only from above, as thick as the median of the
    edges it sees: a top or a seat is as thick all round. The far rim of a top seen from above
    is hidden, and it is often the one the arm across the object from the human reaches."""
    if not found or not unseen:
        return []
    thickness = float(np.median([f.lengths.min() for f in found]))
    d = config.face_plane_distance
    out: list[Face] = []
    for border in unseen:
        edge = _unseen_edge(border, thickness)
        if edge is not None and not any(same_place(edge, f, d) for f in known + found + out):
            out.append(edge)
    return out


def _edge(border: Border, thin: float, config: PrePlannerConfig) -> Face | None:
    """The thin face on a border, or None where the points behind it do not make one.

    The thin face lies where its own points are, the median of their ``beyond``: the large
    face's rectangle spans its noisiest extreme points, 1-2 cm past the true border at 2 m.
    Where they are mostly mirror images (the hidden side of a top seen from above, ``seen``)
    it lies at the top's own outermost points instead, as ``_unseen_edge``: the mirror plane
    sits where the depth noise pushes the near sides, the far side's images about 1 cm inside
    it at 2 m.
    """
    c, d = config, config.face_plane_distance
    face, band, slot, depth, beyond = border.face, border.band, border.slot, border.depth, border.beyond
    below = depth[band] > d / 2  # behind the face: the edge's own side
    if np.count_nonzero(below) < max(c.face_min_points // 2, 3):
        return None
    deepest = _attached_depth(slot[below], depth[band[below]], 2 * d)
    filled = np.sort(deepest[deepest > 0])
    if not len(filled):  # nothing behind the border is attached to the face
        return None
    thickness = float(filled[(len(filled) - 1) // 2] + filled[len(filled) // 2]) / 2  # the median
    fill = np.count_nonzero(deepest > 0) / (border.slots or len(deepest))
    if not face.noise(d) <= thickness <= thin or fill < c.face_min_fill:
        return None
    # deeper points (a flush leg) stay obstacles; the face's own points at the border do not
    within = depth[band] <= thickness + d
    mine = within & below
    slots, out = slot[mine], beyond[band[mine]]
    if border.seen is not None and np.count_nonzero(band[mine] >= border.seen) > len(out) / 2:
        own = _outermost(border, ~below & (band < border.seen))
        if len(own[0]) >= 3:
            slots, out = own
    return _thin_face(border, band[within], _level(border, slots, out), thickness, fill)


def _unseen_edge(border: Border, thickness: float) -> Face | None:
    """The thin face, ``thickness`` thick, on a border with the face's points and nothing
    behind them: at the median over the slots of the face's outermost point in each."""
    slots, outermost = _outermost(border, np.ones(len(border.band), dtype=bool))
    fill = len(outermost) / border.slot_count()
    if len(outermost) < 3 or fill < UNSEEN_FILL:
        return None
    return _thin_face(border, border.band, _level(border, slots, outermost), thickness, fill)


def _outermost(border: Border, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, the ``beyond`` [m] of the outermost of the band's points that ``mask`` (over
    the band) selects: (the slots that have one, those values)."""
    band, slot = border.band[mask], border.slot[mask]
    if not len(band):
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    order = np.lexsort((-border.beyond[band], slot))  # per slot, the outermost point first
    first = np.r_[True, slot[order][1:] != slot[order][:-1]]
    return slot[order[first]], border.beyond[band[order[first]]]


class Level(NamedTuple):
    """Where an edge's outer side lies: ``offset`` [m] beyond its border's midpoint, turning
    ``slope`` [m/m] further out per metre along the border, and its ``reach`` (``Face.reach``:
    3 RMS of the levels about that line, as a fitted face's is of its points' distances)."""

    offset: float
    slope: float
    reach: float


def _level(border: Border, slot: np.ndarray, beyond: np.ndarray) -> Level:
    """The line of an edge's levels ``beyond`` [m] (one per point or per slot, in ``slot``): its
    slope fitted to the slots' medians, its offset the median of the levels less the slope's
    part. No slope unless it is at least three standard errors (``TURN_ERRORS``) and at most
    ``MAX_TURN``, fitted on at least four slots: a border along the edge has none."""
    slots, inverse = np.unique(slot, return_inverse=True)
    along = (slots + 0.5) * SLOT - border.length / 2  # the slots' centres from the border's midpoint
    slope = 0.0
    if len(slots) >= 4:
        order = np.lexsort((beyond, inverse))  # each slot's levels in turn, in order
        count = np.bincount(inverse)
        first = np.cumsum(count) - count
        ranked = beyond[order]
        medians = (ranked[first + (count - 1) // 2] + ranked[first + count // 2]) / 2
        (fit, _), residual = np.polyfit(along, medians, 1, full=True)[:2]
        spread = np.sum((along - along.mean()) ** 2)
        error = np.sqrt(float(residual[0]) / (len(along) - 2) / spread) if len(residual) else 0.0
        if TURN_ERRORS * error < abs(fit) <= np.tan(MAX_TURN):
            slope = float(fit)
    rest = beyond - slope * along[inverse]
    offset = float(np.median(rest))
    return Level(offset, slope, 3 * float(np.sqrt(np.mean((rest - offset) ** 2))))


def _thin_face(border: Border, region: np.ndarray, level: Level, thickness: float, fill: float) -> Face:
    """The Face of a thin edge whose outer side lies along ``level`` beyond the border."""
    face, along, normal, length = border.face, border.along, border.normal, border.length
    if level.slope:
        along = along + level.slope * normal
        along = along / np.linalg.norm(along)
        normal = cross(along, face.normal)
        normal = normal if normal @ border.normal > 0 else -normal
    axes = np.vstack([along, cross(normal, along)])
    lengths = np.array([length, thickness])
    if lengths[1] > lengths[0]:
        axes, lengths = np.vstack([axes[1], -axes[0]]), lengths[::-1]
    side = border.point + border.normal * level.offset
    return Face(side - face.normal * thickness / 2, normal, axes, lengths, fill, level.reach, region)


def _attached_depth(slot: np.ndarray, depth: np.ndarray, gap: float) -> np.ndarray:
    """Per slot, the depth [m] where the points behind a border first stop (a gap > ``gap``).

    Args:
        slot: (N,) int slot index of each point (>= 0).
        depth: (N,) depth of each point behind the face [m], > 0.
    Returns:
        (slot.max() + 1,) the deepest depth of each slot's first run of points that starts
        within ``gap`` of the face; 0 where a slot has none.
    """
    order = np.lexsort((depth, slot))
    s, z = slot[order], depth[order]
    first = np.r_[True, s[1:] != s[:-1]]
    run = np.cumsum(first | np.r_[True, np.diff(z) > gap]) - 1  # run id of each point
    run_end = np.r_[np.flatnonzero(np.diff(run)), len(run) - 1]  # last point of each run
    out = np.zeros(s.max() + 1)
    starts = np.flatnonzero(first)
    attached = z[starts] <= gap
    out[s[starts[attached]]] = z[run_end[run[starts[attached]]]]
    return out
