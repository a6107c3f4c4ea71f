"""Minimal OBJ reading/writing (positions and polygon faces only), no Blender needed."""
import numpy as np

from .mesh import MeshError, PolyMesh


def read_obj(path, *, drop_unused=True):
    """Read ``v`` and ``f`` records of an OBJ file (1-based or negative indices, ``v/vt/vn`` allowed).

    Returns a :class:`PolyMesh`; unused vertices are dropped by default (see ``PolyMesh.vertex_ids``).
    """
    verts, faces = [], []
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
            elif line.startswith("f "):
                idx = []
                for tok in line.split()[1:]:
                    i = int(tok.split("/")[0])
                    idx.append(i - 1 if i > 0 else len(verts) + i)
                faces.append(idx)
    if not faces:
        raise MeshError(f"{path}: no faces")
    return PolyMesh(np.asarray(verts, dtype=np.float64), faces, drop_unused=drop_unused)


def write_obj(path, vertices, faces_csr):
    """Write vertices (nV, 3) and faces given as (offsets, corner_vertices) to an OBJ file."""
    offsets, corners = faces_csr
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in np.asarray(vertices)))
        c1 = np.asarray(corners) + 1
        for a, b in zip(offsets[:-1], offsets[1:]):
            fh.write("f " + " ".join(map(str, c1[a:b])) + "\n")
