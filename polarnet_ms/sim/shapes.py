"""Building blocks of the shape tasks (place_shape_in_shape_sorter, insert_onto_square_peg): flat
regions with holes cut into convex pieces, the five sorter shapes and the sorter box with their
holes, the square ring and the peg base with its pillars, and how a top-down hand carries a held
object to a chosen place (carry poses from the object's pose in the hand).

As elsewhere in :mod:`polarnet_ms.sim`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, angles radians, colours RGB in [0, 1], poses SAPIEN (wxyz).
Footprints are (k, 2) counter-clockwise polygons in an object's own (x, y) plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import add_box, material, with_solver_iterations
from .meshes import cached_mesh_file
from .poses import hand_and_object, yaw_of, yaw_pose
from .waypoints import TOP_DOWN

_EPS = 1e-9


# ----- flat regions with holes ------------------------------------------------------------------
def _cross(o, a, b) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _simplified(points) -> np.ndarray:
    """A closed polygon without repeated or collinear vertices."""
    pts = [np.asarray(p, dtype=np.float64) for p in points]
    changed = True
    while changed and len(pts) > 2:
        changed = False
        for i in range(len(pts)):
            prev, here, nxt = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
            if np.linalg.norm(here - prev) < 1e-7 or abs(_cross(prev, here, nxt)) < 1e-12:
                del pts[i]
                changed = True
                break
    return np.array(pts)


def _is_convex(polygon: np.ndarray) -> bool:
    n = len(polygon)
    return n >= 3 and all(_cross(polygon[i - 1], polygon[i], polygon[(i + 1) % n]) > -1e-12 for i in range(n))


def convex_pieces(outer: np.ndarray, holes=()) -> list[np.ndarray]:
    """Convex polygons (counter-clockwise) tiling the region inside ``outer`` and outside ``holes``
    (disjoint, strictly inside ``outer``): the region is cut into vertical slabs at every vertex,
    each slab into trapezoids between boundary edges, and neighbouring trapezoids that share a
    whole side are merged while the merged piece stays convex."""
    rings = [np.asarray(outer, dtype=np.float64)] + [np.asarray(h, dtype=np.float64) for h in holes]
    edges = [(ring[i], ring[(i + 1) % len(ring)]) for ring in rings for i in range(len(ring))]
    xs = np.unique(np.round(np.concatenate(rings)[:, 0], 10))
    done, open_pieces = [], []          # a piece: its lower and upper chains, left to right
    for x0, x1 in zip(xs[:-1], xs[1:]):
        crossing = []
        for a, b in edges:
            if min(a[0], b[0]) <= x0 + _EPS and max(a[0], b[0]) >= x1 - _EPS:
                at = lambda x, a=a, b=b: a[1] + (b[1] - a[1]) * (x - a[0]) / (b[0] - a[0])  # noqa: E731
                crossing.append((at((x0 + x1) / 2), at(x0), at(x1)))
        crossing.sort()
        still_open = []
        for lower, upper in zip(crossing[0::2], crossing[1::2]):   # inside between crossings 2k and 2k+1
            left_lo, left_hi = np.array([x0, lower[1]]), np.array([x0, upper[1]])
            right_lo, right_hi = np.array([x1, lower[2]]), np.array([x1, upper[2]])
            for k, piece in enumerate(open_pieces):
                if np.linalg.norm(piece[0][-1] - left_lo) < 1e-9 and np.linalg.norm(piece[1][-1] - left_hi) < 1e-9:
                    grown = (piece[0] + [right_lo], piece[1] + [right_hi])
                    if _is_convex(_simplified(grown[0] + grown[1][::-1])):
                        del open_pieces[k]
                        still_open.append(grown)
                        break
            else:
                still_open.append(([left_lo, right_lo], [left_hi, right_hi]))
        done.extend(open_pieces)
        open_pieces = still_open
    done.extend(open_pieces)
    polygons = [_simplified(lower + upper[::-1]) for lower, upper in done]
    return [p for p in polygons if len(p) >= 3 and _area(p) > 1e-8]


def _area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def offset_polygon(polygon: np.ndarray, distance: float) -> np.ndarray:
    """``polygon`` grown by ``distance`` normal to every edge (mitred corners)."""
    p = np.asarray(polygon, dtype=np.float64)
    out = []
    for i in range(len(p)):
        normals = []
        for a, b in ((p[i - 1], p[i]), (p[i], p[(i + 1) % len(p)])):
            d = (b - a) / np.linalg.norm(b - a)
            normals.append(np.array([d[1], -d[0]]))     # outward for a counter-clockwise polygon
        n1, n2 = normals
        out.append(p[i] + distance * (n1 + n2) / (1.0 + float(n1 @ n2)))
    return np.array(out)


def placed(polygon: np.ndarray, xy, yaw: float) -> np.ndarray:
    """``polygon`` turned by ``yaw`` and moved to ``xy``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.asarray(polygon) @ np.array([[c, s], [-s, c]]) + np.asarray(xy, dtype=np.float64)


def _prism(polygon: np.ndarray, z0: float, z1: float):
    import trimesh

    points = np.vstack([np.column_stack([polygon, np.full(len(polygon), z)]) for z in (z0, z1)])
    return trimesh.convex.convex_hull(points)


def region_meshes(outer: np.ndarray, holes, z0: float, z1: float):
    """(visual mesh, convex collision pieces) of the region between ``outer`` and ``holes``
    extruded from height ``z0`` to ``z1``."""
    import trimesh

    pieces = convex_pieces(outer, holes)
    vertices, faces = [], []

    def add(quad_or_tri):
        base = sum(len(v) for v in vertices)
        vertices.append(np.asarray(quad_or_tri))
        faces.extend([[base, base + k, base + k + 1] for k in range(1, len(quad_or_tri) - 1)])

    for piece in pieces:                                   # top (normal +z) and bottom (-z) faces
        add(np.column_stack([piece, np.full(len(piece), z1)]))
        add(np.column_stack([piece[::-1], np.full(len(piece), z0)]))
    for ring in [np.asarray(outer)] + [np.asarray(h)[::-1] for h in holes]:  # solid on each edge's left
        for a, b in zip(ring, np.roll(ring, -1, axis=0)):
            add([[*a, z0], [*b, z0], [*b, z1], [*a, z1]])
    visual = trimesh.Trimesh(np.vstack(vertices), np.array(faces), process=True)
    return visual, [_prism(p, z0, z1) for p in pieces]


def _add_region(builder, key: str, outer, holes, z0: float, z1: float, rgb, density: float = 1000.0) -> None:
    """Visual and convex collision pieces of an extruded region; ``key`` names the cached mesh
    files and must change with the geometry."""
    import trimesh

    made = {}

    def meshes():
        if not made:
            made["visual"], made["pieces"] = region_meshes(outer, holes, z0, z1)
        return made["visual"], made["pieces"]

    visual = cached_mesh_file(f"{key}_visual.obj", lambda: meshes()[0])
    collision = cached_mesh_file(f"{key}_pieces.obj", lambda: trimesh.Scene(meshes()[1]))
    builder.add_visual_from_file(visual, material=material(rgb))
    builder.add_multiple_convex_collisions_from_file(collision, density=density)


def _geometry_key(*arrays) -> str:
    import hashlib

    digest = hashlib.sha1(b"".join(np.round(np.asarray(a, dtype=np.float64), 7).tobytes() for a in arrays))
    return digest.hexdigest()[:12]


# ----- the five sorter shapes -------------------------------------------------------------------
def regular_polygon(n: int, apothem: float, first_vertex_angle: float = 0.0) -> np.ndarray:
    angles = first_vertex_angle + 2 * np.pi * np.arange(n) / n
    radius = apothem / np.cos(np.pi / n)
    return radius * np.column_stack([np.cos(angles), np.sin(angles)])


def _line_hit(origin, direction, a, b) -> np.ndarray:
    """Where the ray ``origin + t * direction`` meets the line through ``a`` and ``b``."""
    t, _ = np.linalg.solve(np.column_stack([direction, a - b]), a - origin)
    return origin + t * direction


def star_polygon(tip_radius: float, notch_radius: float, blunt: float, points: int = 5) -> np.ndarray:
    """A star with its first tip on +x, each tip cut ``blunt`` short by two facets that face the
    two directions from which a pair of parallel finger pads pinches it (tip ``k`` against tip
    ``k + 2``): the pads then press on faces, not on an edge that jitters between them."""
    step = 2 * np.pi / points
    facing = np.pi / 2 - step                  # a facet's normal, off its tip's direction
    ring = []
    for k in range(points):
        phi = k * step
        tip = tip_radius * np.array([np.cos(phi), np.sin(phi)])
        apex = (tip_radius - blunt) * np.array([np.cos(phi), np.sin(phi)])
        before, after = (notch_radius * np.array([np.cos(phi + s * step / 2), np.sin(phi + s * step / 2)])
                         for s in (-1, 1))
        ring.append(before)
        ring.append(_line_hit(apex, -np.array([np.cos(phi + np.pi / 2 - facing), np.sin(phi + np.pi / 2 - facing)]),
                              before, tip))
        ring.append(apex)
        ring.append(_line_hit(apex, np.array([np.cos(phi + np.pi / 2 + facing), np.sin(phi + np.pi / 2 + facing)]),
                              tip, after))
    return np.array(ring)


def crescent_polygon(radius: float, bite_offset: float, flat_half_width: float, segments: int = 16) -> np.ndarray:
    """A crescent moon: a disk of ``radius`` minus an equal disk moved ``bite_offset`` along +x
    (its horns point +x), its frame at the first disk's centre. The bottom of the bite is a flat
    ``2 * flat_half_width`` wide, for a finger pad to press on (a pad's corners in a round bite
    sink into it and fling the moon when they let go)."""
    half_chord = np.sqrt(radius ** 2 - (bite_offset / 2) ** 2)       # horn tips at x = bite_offset / 2
    tip = np.arctan2(half_chord, bite_offset / 2)                     # ... seen from the disk's centre
    outer = np.linspace(tip, 2 * np.pi - tip, segments + 1)           # round the back
    flat = np.arcsin(flat_half_width / radius)
    inner = np.linspace(flat, tip, segments // 4 + 1)[:-1]            # the bite's edge, mirrored about its centre
    inner = np.concatenate([-inner[::-1], inner])
    return np.vstack([radius * np.column_stack([np.cos(outer), np.sin(outer)]),
                      np.column_stack([bite_offset - radius * np.cos(inner), radius * np.sin(inner)])])


PAD_HALF_WIDTH = 0.008   # the Panda finger pads are 1.75 cm wide


def _clipped(polygon: np.ndarray, direction: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Vertices of ``polygon`` cut to the band ``lo <= p . direction <= hi`` (Sutherland-Hodgman;
    for a non-convex polygon the pieces come joined, which keeps their extremes)."""
    points = np.asarray(polygon, dtype=np.float64)
    for sign, limit in ((1.0, hi), (-1.0, -lo)):
        inside = sign * (points @ direction) <= limit
        out = []
        for i in range(len(points)):
            a, b = points[i - 1], points[i]
            ina, inb = inside[i - 1], inside[i]
            if ina != inb:
                da, db = sign * (a @ direction) - limit, sign * (b @ direction) - limit
                out.append(a + (b - a) * da / (da - db))
            if inb:
                out.append(b)
        points = np.array(out)
    return points


@dataclass(frozen=True)
class SorterShape:
    """A prism standing on its ``footprint``: ``period`` is its yaw symmetry; ``grip_axes`` the
    directions (shape frame) along which the fingers may close across it, the expert's first."""
    name: str
    footprint: np.ndarray
    height: float
    rgb: tuple
    period: float
    grip_axes: tuple

    def grip_centre(self, axis: float, pad_half_width: float = PAD_HALF_WIDTH) -> np.ndarray:
        """(x, y) in the shape frame for the TCP of fingers closing along ``axis``: on the line
        through the shape's extreme vertices that way (ties averaged), midway between where pads
        ``2 * pad_half_width`` wide centred on that line first touch the footprint."""
        u, v = np.array([np.cos(axis), np.sin(axis)]), np.array([-np.sin(axis), np.cos(axis)])
        along = self.footprint @ u
        ends = [self.footprint[np.abs(along - extreme) < 1e-6].mean(axis=0) for extreme in (along.max(), along.min())]
        lateral = float((ends[0] + ends[1]) @ v / 2)
        band = _clipped(self.footprint, v, lateral - pad_half_width, lateral + pad_half_width) @ u
        return lateral * v + u * (band.max() + band.min()) / 2

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.footprint, axis=1).max())


def _triangle(side: float) -> np.ndarray:
    return regular_polygon(3, side / (2 * np.sqrt(3)), np.pi / 2)


SORTER_SHAPES = {s.name: s for s in (
    SorterShape("cube", regular_polygon(4, 0.0209, np.pi / 4), 0.0418, (0.0, 0.85, 1.0), np.pi / 2,
                (0.0, np.pi / 2)),                                          # across faces
    SorterShape("cylinder", regular_polygon(24, 0.02375), 0.0418, (1.0, 0.41, 1.0), 2 * np.pi / 24,
                tuple(np.pi * k / 6 for k in range(6))),
    SorterShape("triangular prism", _triangle(0.046), 0.039, (1.0, 0.7, 0.7), 2 * np.pi / 3,
                tuple(np.pi / 2 + 2 * np.pi * k / 3 for k in range(3))),
    SorterShape("star", star_polygon(0.0355, 0.0178, 0.0075), 0.035, (1.0, 0.99, 0.0), 2 * np.pi / 5,
                tuple(np.pi / 2 + 2 * np.pi * k / 5 for k in range(5))),     # tip against opposite tip
    SorterShape("moon", crescent_polygon(0.03, 0.02, 0.011), 0.035, (0.62, 0.99, 0.6), 2 * np.pi,
                (0.0,)),                 # from the back into the bite
)}


# PhysX position iterations for the island of a gripped object. With the scene's 15 the fingers
# sink 2-3 mm into what they squeeze (more at a corner), the object jitters between the pads, and
# it is flung when they let go; with these the pinch converges (~0.2 mm).
GRIPPED_SOLVER_ITERATIONS = 50


def build_sorter_shape(scene, shape: SorterShape, density: float = 500.0):
    """A dynamic prism, its frame at its centre (footprint origin, half its height)."""
    builder = scene.create_actor_builder()
    key = f"sorter_shape_{_geometry_key(shape.footprint, [shape.height])}"
    _add_region(builder, key, shape.footprint, (), -shape.height / 2, shape.height / 2, shape.rgb, density)
    builder.initial_pose = sapien.Pose(p=[0, 0, shape.height / 2])
    return with_solver_iterations(builder.build(name=shape.name.replace(" ", "_")), GRIPPED_SOLVER_ITERATIONS)


# ----- the sorter box ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SorterBox:
    """A closed box: a top plate ``size`` square and ``plate`` thick whose top is ``top`` above
    the table, on four walls ``wall`` thick."""
    size: float = 0.20
    top: float = 0.13
    plate: float = 0.01
    wall: float = 0.01
    rgb: tuple = (0.92, 0.92, 0.9)


SORTER = SorterBox()


def build_shape_sorter(scene, name: str, holes: list[np.ndarray], box: SorterBox = SORTER):
    """A static sorter box, its frame on the table under the plate's centre; ``holes`` are
    footprints in that frame, cut through the plate."""
    builder = scene.create_actor_builder()
    half = box.size / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    key = f"sorter_plate_{_geometry_key(square, [box.top, box.plate], *holes)}"
    _add_region(builder, key, square, holes, box.top - box.plate, box.top, box.rgb)
    wall_h = (box.top - box.plate) / 2
    for sign in (-1, 1):
        add_box(builder, (sign * (half - box.wall / 2), 0, wall_h), (box.wall / 2, half, wall_h), box.rgb)
        add_box(builder, (0, sign * (half - box.wall / 2), wall_h), (half - box.wall, box.wall / 2, wall_h), box.rgb)
    builder.initial_pose = sapien.Pose()
    return builder.build_static(name=name)


# ----- square ring and peg base -----------------------------------------------------------------
@dataclass(frozen=True)
class SquareRing:
    outer: float = 0.05
    inner: float = 0.033
    height: float = 0.01
    rgb: tuple = (0.23, 0.75, 1.0)


RING = SquareRing()


def build_square_ring(scene, name: str, ring: SquareRing = RING, mass: float = 0.02):
    """A dynamic square ring of four bars (convex parts), its frame at its centre."""
    builder = scene.create_actor_builder()
    half, wall = ring.outer / 2, (ring.outer - ring.inner) / 2
    density = mass / (ring.height * (ring.outer ** 2 - ring.inner ** 2))
    for sign in (-1, 1):
        add_box(builder, (sign * (half - wall / 2), 0, 0), (wall / 2, half, ring.height / 2), ring.rgb, density=density)
        add_box(builder, (0, sign * (half - wall / 2), 0), (half - wall, wall / 2, ring.height / 2), ring.rgb,
                density=density)
    builder.initial_pose = sapien.Pose(p=[0, 0, ring.height / 2])
    return with_solver_iterations(builder.build(name=name), GRIPPED_SOLVER_ITERATIONS)


@dataclass(frozen=True)
class PegBase:
    """A base plate ``base`` (x, y, z) with square pillars ``pillar`` (x, y, z) standing on it at
    ``pillar_x`` along its length."""
    base: tuple = (0.40, 0.10, 0.02)
    pillar: tuple = (0.025, 0.025, 0.12)
    pillar_x: tuple = (-0.125, 0.0, 0.125)
    rgb: tuple = (0.55, 0.55, 0.55)


PEG = PegBase()


def build_peg_base(scene, name: str, peg: PegBase = PEG):
    """(base, [pillars]): static actors, the base's frame on the table under its centre, each
    pillar's on the base top under the pillar's axis (recoloured one by one)."""
    base = scene.create_actor_builder()
    add_box(base, (0, 0, peg.base[2] / 2), [s / 2 for s in peg.base], peg.rgb)
    base.initial_pose = sapien.Pose()
    pillars = []
    for k in range(len(peg.pillar_x)):
        builder = scene.create_actor_builder()
        add_box(builder, (0, 0, peg.pillar[2] / 2), [s / 2 for s in peg.pillar], peg.rgb)
        builder.initial_pose = sapien.Pose()
        pillars.append(builder.build_static(name=f"{name}_pillar{k}"))
    return base.build_static(name=name), pillars


# ----- carrying -----------------------------------------------------------------------------------
def carry_pose(hand: sapien.Pose, held: sapien.Pose, xyz, yaw: float) -> sapien.Pose:
    """The top-down TCP pose that puts an object held with the hand at ``hand`` and the object
    at ``held`` (both world) at world ``xyz`` (its frame) and yaw ``yaw``: the object's offset,
    height and turn in the hand are kept."""
    turn = yaw - yaw_of(held)
    c, s = np.cos(turn), np.sin(turn)
    offset = np.array([[c, -s], [s, c]]) @ (np.asarray(hand.p[:2]) - np.asarray(held.p[:2]))
    tcp = np.asarray(xyz, dtype=np.float64) + [*offset, hand.p[2] - held.p[2]]
    return yaw_pose(tcp, yaw_of(hand) + turn) * TOP_DOWN


def carry_held(agent, actor, grasp: sapien.Pose, grasped_at: sapien.Pose, xyz, yaw: float) -> sapien.Pose:
    """:func:`carry_pose` for ``actor`` in ``agent``'s hand: from their poses now while it is held,
    else (the reset's reachability check, before the grasp) from the planned ``grasp`` of the
    actor at ``grasped_at``."""
    return carry_pose(*hand_and_object(agent, actor, grasp, grasped_at), xyz, yaw)
