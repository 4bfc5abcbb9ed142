"""Finely tessellated visual meshes for bodies that touch a gel pad.

The gel's depth camera sees *visual* shapes. TinyRenderer's primitive visuals are not accurate at the
millimetre scale of an imprint (measured, pybullet 3.2.7): cylinders and capsules are inflated by ~0.9 mm
in radius and length, and spheres are coarse polyhedra (a 2 mm press shows a pentagon). Boxes are exact.
Give anything that touches a pad a box visual or one of these meshes (outward-facing triangles: TinyRenderer
culls back faces).

    vis = client.createVisualShape(p.GEOM_MESH, rgbaColor=rgba, **cylinder_mesh(0.004, 0.03))
"""
from __future__ import annotations

import numpy as np

from vitacbullet.io import write_bytes_atomic


def _mesh(verts, tris) -> dict:
    return {"vertices": np.asarray(verts, dtype=float).tolist(),
            "indices": np.asarray(tris, dtype=int).reshape(-1).tolist()}


def sphere_mesh(radius: float, segments: int = 48) -> dict:
    """UV sphere centred at the origin; ``segments`` around, segments // 2 from pole to pole."""
    rings = max(segments // 2, 4)
    verts = [[0, 0, -radius]]
    for i in range(1, rings):
        th = np.pi * i / rings - np.pi / 2
        for j in range(segments):
            ph = 2 * np.pi * j / segments
            verts.append([radius * np.cos(th) * np.cos(ph), radius * np.cos(th) * np.sin(ph), radius * np.sin(th)])
    verts.append([0, 0, radius])
    top = len(verts) - 1
    tris = []
    ring = lambda i, j: 1 + (i - 1) * segments + (j % segments)  # noqa: E731
    for j in range(segments):
        tris.append([0, ring(1, j + 1), ring(1, j)])
        tris.append([top, ring(rings - 1, j), ring(rings - 1, j + 1)])
    for i in range(1, rings - 1):
        for j in range(segments):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
            tris += [[a, b, c], [a, c, d]]
    return _mesh(verts, tris)


def cylinder_mesh(radius: float, length: float, segments: int = 64) -> dict:
    """Closed cylinder along z centred at the origin (pybullet's GEOM_CYLINDER convention)."""
    hl = length / 2
    ang = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], 1)
    verts = [[x, y, -hl] for x, y in ring] + [[x, y, hl] for x, y in ring] + [[0, 0, -hl], [0, 0, hl]]
    bot_c, top_c = 2 * segments, 2 * segments + 1
    tris = []
    for j in range(segments):
        k = (j + 1) % segments
        tris += [[j, k, segments + k], [j, segments + k, segments + j]]
        tris += [[bot_c, k, j], [top_c, segments + j, segments + k]]
    return _mesh(verts, tris)


def box_ring_mesh(outer: float, inner: float, height: float, segments: int = 64) -> dict:
    """Annulus (ring indenter) along z: outer/inner radius, centred at the origin."""
    hl = height / 2
    ang = 2 * np.pi * np.arange(segments) / segments
    co, si = np.cos(ang), np.sin(ang)
    verts = []
    for r, z in ((outer, -hl), (outer, hl), (inner, -hl), (inner, hl)):
        verts += [[r * c, r * s, z] for c, s in zip(co, si)]
    ob, ot, ib, it = (np.arange(segments) + k * segments for k in range(4))
    tris = []
    for j in range(segments):
        k = (j + 1) % segments
        tris += [[ob[j], ob[k], ot[k]], [ob[j], ot[k], ot[j]]]      # outer wall, facing out
        tris += [[ib[j], it[k], ib[k]], [ib[j], it[j], it[k]]]      # inner wall, facing the hole
        tris += [[ob[j], ib[k], ob[k]], [ob[j], ib[j], ib[k]]]      # bottom, facing -z
        tris += [[ot[j], ot[k], it[k]], [ot[j], it[k], it[j]]]      # top, facing +z
    return _mesh(verts, tris)


def write_obj(mesh: dict, path) -> None:
    """Write a mesh from this module as a Wavefront OBJ (for a URDF ``<mesh filename=...>`` visual)."""
    v = np.asarray(mesh["vertices"], float)
    f = np.asarray(mesh["indices"], int).reshape(-1, 3) + 1
    lines = [f"v {a:.7g} {b:.7g} {c:.7g}" for a, b, c in v] + [f"f {a} {b} {c}" for a, b, c in f]
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())
