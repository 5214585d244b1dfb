"""Polygon geometry of the flat-region objects (the shape sorter's plate and shapes, the peg tasks):
footprints as (k, 2) counter-clockwise polygons in an object's own (x, y) plane, metres and radians.
Regions with holes cut into convex pieces and extruded into meshes (trimesh) for SAPIEN's convex
collisions; regular, star and crescent outlines; grown, placed and clipped polygons."""

from __future__ import annotations

import numpy as np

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


# ----- outlines ---------------------------------------------------------------------------------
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


def clipped(polygon: np.ndarray, direction: np.ndarray, lo: float, hi: float) -> np.ndarray:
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
