"""Test meshes shared by the dec tests: generated families and the bundled real meshes (tests/data)."""
import os

import numpy as np

import dec
from dec import primitives as P
from dec.io import read_obj

DATA = os.path.join(os.path.dirname(__file__), "data")


def data_mesh(name):
    return read_obj(os.path.join(DATA, name + ".obj"))


def nonplanar_quads(N=6, amp=0.15, seed=1):
    """A quad grid with random heights: every face non-planar."""
    m = P.grid(N, "quad", jitter=0.2, seed=seed)
    v = m.vertices.copy()
    v[:, 2] = amp * np.random.default_rng(seed).standard_normal(len(v))
    return dec.PolyMesh(v, [list(m.face(f)) for f in range(m.n_faces)])


def mixed_planar(seed=3):
    """A planar jittered mesh of triangles and hexagons (the brick pattern's boundary quads split)."""
    m = P.hexquad(8, jitter=0.2, seed=seed)
    faces = [list(m.face(f)) for f in range(m.n_faces)]
    out = []
    for f in faces:
        if len(f) == 4:
            out += [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]
        else:
            out.append(f)
    return dec.PolyMesh(m.vertices, out)


def polygon_torus(N, jitter=0.25, seed=0, R=1.0, r=0.5):
    """A jittered 2N x N torus (P.torus: vertices moved along the surface by ``jitter`` cells) with
    mixed faces: in every third ring the quads are merged in pairs into hexagons, in the next one
    split into triangles (diagonals alternating), the third ring keeps its quads. N a multiple of 3."""
    nu, nv = 2 * N, N
    m = P.torus(nu, nv, R, r, jitter=jitter, seed=seed)
    idx = lambda a, b: (a % nu) * nv + (b % nv)          # noqa: E731  (P.torus's vertex numbering)
    faces = []
    for b in range(nv):
        a = np.arange(nu)
        q = np.stack([idx(a, b), idx(a + 1, b), idx(a + 1, b + 1), idx(a, b + 1)], axis=1)
        if b % 3 == 0:                                       # hexagons: quads (a, a+1) merged
            faces += [list(f) for f in np.stack([q[0::2, 0], q[0::2, 1], q[1::2, 1], q[1::2, 2],
                                                 q[0::2, 2], q[0::2, 3]], axis=1)]
        elif b % 3 == 1:                                     # triangles, alternating diagonals
            even, odd = q[0::2], q[1::2]
            faces += [list(f) for f in np.concatenate([even[:, [0, 1, 3]], even[:, [1, 2, 3]],
                                                       odd[:, [0, 1, 2]], odd[:, [0, 2, 3]]])]
        else:
            faces += [list(f) for f in q]
    return dec.PolyMesh(m.vertices, faces)


PLANAR = {
    "tri grid": lambda: P.grid(6, "tri"),
    "quad grid": lambda: P.grid(6, "quad"),
    "quad jittered": lambda: P.grid(7, "quad", jitter=0.25, seed=2),
    "hexquad": lambda: P.hexquad(8, jitter=0.15, seed=5),
    "mixed tri/hex": mixed_planar,
    "L-plane (non-convex)": lambda: data_mesh("L-plane"),
    "tetris (non-convex, 4..10-gons)": lambda: data_mesh("tetris"),
}

CURVED = {
    "non-planar quads": nonplanar_quads,
    "bilinear non-planar": lambda: data_mesh("bilinear_nonplanar"),
    "quad torus": lambda: P.torus(12, 6),
    "uv sphere": lambda: P.uv_sphere(10, 6),
    "spot cage (tri/quad/pent)": lambda: data_mesh("spot_control_mesh"),
    "blub cage": lambda: data_mesh("blub_control_mesh"),
    "hexaSphere (5/6/7-gons)": lambda: data_mesh("hexaSphere"),
    "dodecahedron": lambda: data_mesh("dodecahedron_poly"),
    "toroidal tet (genus 3)": lambda: data_mesh("catmark_toroidal_tet"),
}

ALL = {**PLANAR, **CURVED}
