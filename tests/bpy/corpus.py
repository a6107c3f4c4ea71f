"""The bad-input corpus of issue 7 ("Real meshes are messy"), built in code.

Every :class:`Case` builds its scene with the Blender API (``Mesh.from_pydata`` and, where
Blender's own tools cannot make the input, low-level attribute writes), names the documented
outcome of DEC Smooth on it and the property that outcome must have:

* ``WORKED``  — FINISHED; the result is finite and ``check`` asserts a property of it;
* ``ERROR``   — CANCELLED with an ERROR report matching ``message`` (the caller gets
  RuntimeError("Error: ...")), every mesh exactly as it was;
* ``NOTHING`` — nothing to do (no faces, nothing selected, every vertex fixed): CANCELLED with a
  WARNING matching ``message``, every mesh exactly as it was;
* ``POLL``    — the operator is not available (poll fails with the message ``message``).

tests/bpy/test_robustness.py runs every case, snapshots every object before and after (every mesh
attribute including topology, UV maps, shape keys, vertex groups, materials; the object's
modifiers, transform, selection and mode) and checks that only what the outcome allows changed.
``fix`` cases also apply the fix the ERROR message suggests and check that DEC Smooth then works.

Add the cases of every new operator here (issue 7: "extend the corpus with each").
"""
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np

DATA = Path(__file__).parents[1] / "data"
#: Research-only meshes are never copied into the repository; read them from the shared collection.
SHARED_MESHES = Path(__file__).parents[2] / ".." / "shared" / "meshes"

WORKED, ERROR, NOTHING, POLL = "worked", "error", "nothing", "poll"


@dataclass
class Case:
    name: str
    input: str                       # what the input is, for the report
    build: Callable                  # build(env) -> Setup (see setup())
    expect: str                      # WORKED | ERROR | NOTHING | POLL
    message: str = ""                # regex the ERROR / WARNING / poll message must match
    props: dict = field(default_factory=dict)          # operator arguments
    check: Optional[Callable] = None  # check(env, setup) -> description of the property asserted
    fix: Optional[Callable] = None    # fix(env, setup): apply the fix the message suggests and return
    #                                   None (the operator must then work), or check a hint -> str
    note: str = ""                   # how Blender stores it, what was repaired, ...
    requires: Optional[Path] = None   # skipped when this file is missing
    operator: str = "mesh.dec_smooth"   # the operator under test (bpy.ops path)


def setup(smoothed=(), **kwargs):
    """What a build returns: ``smoothed`` = the objects whose positions may change (WORKED);
    ``allow`` = {object name: dict(ignore_attributes=..., ignore_shape_keys=...,
    ignore_new_shape_keys=...)} to override what may change per object; ``edit_mode`` = enter
    Edit Mode with these objects before running; anything else is kept for ``check``."""
    return SimpleNamespace(smoothed=list(smoothed), allow=kwargs.pop("allow", {}),
                           edit_mode=kwargs.pop("edit_mode", []), patches=kwargs.pop("patches", []),
                           **kwargs)


# ---------------------------------------------------------------------------------------- builders

def link(env, name, verts, faces=(), edges=(), decorate=True):
    """A new mesh object from vertex/edge/face lists (``Mesh.from_pydata``), selected and active."""
    bpy = env.bpy
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, v)) for v in verts], [tuple(e) for e in edges],
                   [tuple(int(i) for i in f) for f in faces])
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    if decorate:
        decorate_mesh(ob)
    select_only(env, ob)
    return ob


def select_only(env, *objects):
    view_layer = env.bpy.context.view_layer
    for ob in view_layer.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)
    view_layer.objects.active = objects[0] if objects else None


def decorate_mesh(ob, seed=0):
    """Give a mesh the data a real asset carries, so the snapshots prove none of it is lost: a UV
    map, point / edge / face / corner attributes, a vertex group with weights and a material."""
    me = ob.data
    rng = np.random.default_rng(seed)
    nv, ne, nf, nl = len(me.vertices), len(me.edges), len(me.polygons), len(me.loops)
    uv = me.uv_layers.new(name="UVMap")
    if nl:
        uv.data.foreach_set("uv", rng.random(2 * nl, dtype=np.float32))
    for name, domain, kind, size, values in (
            ("weight", 'POINT', 'FLOAT', nv, rng.random(nv, dtype=np.float32)),
            ("crease_edge", 'EDGE', 'FLOAT', ne, rng.random(ne, dtype=np.float32)),
            ("sharp_edge", 'EDGE', 'BOOLEAN', ne, rng.random(ne) < 0.3),
            ("face_id", 'FACE', 'INT', nf, np.arange(nf, dtype=np.int32) * 7)):
        attribute = me.attributes.new(name, kind, domain)
        if size:
            attribute.data.foreach_set("value", values)
    paint = me.color_attributes.new("paint", 'FLOAT_COLOR', 'CORNER')
    if nl:
        paint.data.foreach_set("color", rng.random(4 * nl, dtype=np.float32))
    group = ob.vertex_groups.new(name="deform")
    for i in range(0, nv, 3):
        group.add([i], float(rng.random()), 'REPLACE')
    import bpy                                        # importable here: tests/conftest.py ran first
    me.materials.append(bpy.data.materials.new(f"{ob.name} material"))


def grid_arrays(n=8, m=None, size=2.0, noise=0.0, seed=0, jitter=0.0):
    """(positions (nV, 3), faces, boundary mask) of an n x m quad grid in the z = 0 plane with
    interior z noise of ``noise`` (absolute) and in-plane jitter of ``jitter`` spacings."""
    m = n if m is None else m
    h = size / n
    i, j = np.meshgrid(np.arange(n + 1), np.arange(m + 1))
    p = np.stack([i.ravel() * h - size / 2, j.ravel() * h - size / 2, np.zeros(i.size)], axis=1)
    boundary = ((i == 0) | (i == n) | (j == 0) | (j == m)).ravel()
    rng = np.random.default_rng(seed)
    p[~boundary, 2] = noise * rng.standard_normal(int((~boundary).sum()))
    p[~boundary, :2] += jitter * h * rng.uniform(-1, 1, (int((~boundary).sum()), 2))
    a = (j[:-1, :-1] * (n + 1) + i[:-1, :-1]).ravel()
    faces = np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1).tolist()
    return p, faces, boundary


def grid(env, name="Grid", noise=0.05, **kwargs):
    p, faces, boundary = grid_arrays(noise=noise, **kwargs)
    ob = link(env, name, p, faces)
    return ob, boundary


def import_obj(env, name, path=None):
    env.bpy.ops.wm.obj_import(filepath=str(path or DATA / name))
    ob = env.bpy.context.selected_objects[0]
    decorate_mesh(ob)
    select_only(env, ob)
    return ob


def read_obj_arrays(path):
    """Positions and faces of an OBJ as written (unused vertices kept, unlike Blender's importer)."""
    verts, faces = [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
            elif line.startswith("f "):
                faces.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    return np.array(verts), faces


def csr(env, ob):
    return env.bm.read_faces(ob.data)


def flow(env, positions, faces, **kwargs):
    """What dec.mean_curvature_flow gives (operator defaults), rounded to Blender's float32."""
    kwargs = {"dt": 1.0, "iterations": 3, **kwargs}
    out = env.core.mean_curvature_flow(positions, faces, **kwargs)
    return out.astype(np.float32).astype(np.float64)


def positions(env, ob):
    return env.bm.read_positions(ob.data)


def spread(p):
    return float(np.ptp(p, axis=0).max())


# ---------------------------------------------------------------------------------------- checks

def check_matches_core(env, s):
    """The smoothed object equals the core's flow on its own arrays (computed before the run)."""
    got = positions(env, s.ob)
    np.testing.assert_allclose(got, s.expected, rtol=0, atol=1e-6 * spread(s.expected))
    return "result = dec.mean_curvature_flow on the same arrays (float32)"


# -- generated cases ---------------------------------------------------------------------------------

def b_empty(env):
    link(env, "Empty mesh", [], [])
    return setup()


def b_vertices_only(env):
    link(env, "Point cloud", np.random.default_rng(0).random((5, 3)))
    return setup()


def b_single_face(env):
    ob = link(env, "Single face", [(0, 0, 0), (1, 0, 0), (1.2, 0.9, 0.4), (-0.1, 1.1, 0)], [(0, 1, 2, 3)])
    return setup([ob], ob=ob, before=positions(env, ob))


def non_planarity(p):
    """Smallest singular value of the centred points: 0 for points in a plane."""
    return float(np.linalg.svd(p - p.mean(axis=0), compute_uv=False)[-1])


def c_single_face_free(env, s):
    after = positions(env, s.ob)
    assert np.isfinite(after).all()
    assert non_planarity(after) < 1e-3 * non_planarity(s.before)
    assert 0.9 < spread(after) / spread(s.before) < 1.1
    return "finite; the non-planar quad flattens (non-planarity / 1000) and keeps its size (within 10 %)"


def b_isolated_vertices(env):
    p, faces, _ = grid_arrays(8, noise=0.05, seed=1)
    loose = np.array([[5.0, 5, 5], [1e3, -1e3, 0], [0, 0, 0], p[10], p[40] + [0, 0, 0.3]])
    ob = link(env, "Grid + loose vertices", np.vstack([p, loose]), faces)
    n = len(p)
    expected = flow(env, p, faces)
    return setup([ob], ob=ob, n=n, loose=loose.astype(np.float32).astype(np.float64), expected=expected)


def c_isolated_vertices(env, s):
    after = positions(env, s.ob)
    assert np.array_equal(after[s.n:], s.loose)
    np.testing.assert_allclose(after[:s.n], s.expected, rtol=0, atol=1e-6)
    return ("the 5 loose vertices are bit-identical; the faces are smoothed exactly as without them "
            "(repair: unused vertices are dropped from the flow and left in place)")


def b_loose_edges(env):
    p, faces, _ = grid_arrays(8, noise=0.05, seed=2)
    chain = np.array([[2.0, 0, 0], [2.5, 0.2, 0.1], [3.0, 0, 0.4], [3.5, 0.3, 0]])
    n = len(p)
    edges = [(0, 80), (10, 20), (n, n + 1), (n + 1, n + 2), (n + 2, n + 3), (n + 3, 5)]
    ob = link(env, "Grid + loose edges", np.vstack([p, chain]), faces, edges=edges)
    assert len(ob.data.edges) == 144 + len(edges)
    return setup([ob], ob=ob, n=n, chain=chain, expected=flow(env, p, faces))


def c_loose_edges(env, s):
    after = positions(env, s.ob)
    assert np.array_equal(after[s.n:], s.chain.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(after[:s.n], s.expected, rtol=0, atol=1e-6)
    return ("6 loose edges (diagonals between face vertices and a chain of loose vertices) are ignored: "
            "the faces smooth exactly as without them, the chain's vertices do not move")


def b_repeated_vertex(env):
    p, faces, _ = grid_arrays(4, noise=0.05)
    a, b, c, d = faces[5]
    faces[5] = [a, b, b, c, d]                        # vertex b twice in a row
    ob = link(env, "Repeated vertex", p, faces)
    assert list(ob.data.polygons[5].vertices) == [a, b, b, c, d]
    assert any(tuple(e.vertices) == (b, b) for e in ob.data.edges)
    return setup(ob=ob)


def b_two_vertex_face(env):
    p, faces, _ = grid_arrays(4, noise=0.05)
    ob = link(env, "Two-vertex face", p, faces + [[0, 1]])
    assert ob.data.polygons[16].loop_total == 2
    return setup(ob=ob)


def b_index_out_of_range(env):
    p, faces, _ = grid_arrays(4, noise=0.05)
    ob = link(env, "Corrupt index", p, faces)
    corners = np.empty(len(ob.data.loops), dtype=np.int32)
    attribute = ob.data.attributes[".corner_vert"]
    attribute.data.foreach_get("value", corners)
    corners[22] = 999                                 # face 5, corner 2
    attribute.data.foreach_set("value", corners)
    return setup(ob=ob)


def fix_validate(env, s):
    """Mesh.validate() (the message's suggestion) deletes the invalid face; then DEC Smooth works"""
    assert s.ob.data.validate(verbose=False)
    select_only(env, s.ob)


def b_duplicate_faces(env):
    p, faces, _ = grid_arrays(4, noise=0.05)
    ob = link(env, "Duplicate faces", p, faces + [faces[6]])
    return setup(ob=ob)


def in_edit_mode(env, ob, action):
    bpy = env.bpy
    select_only(env, ob)
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        action(bpy.ops.mesh)
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    select_only(env, ob)


def fix_interior_faces(env, s):
    """Select All by Trait > Interior Faces + Delete Only Faces removes the copy; then DEC Smooth works"""
    def action(mesh):
        mesh.select_mode(type='FACE')
        mesh.select_all(action='DESELECT')
        mesh.select_interior_faces()
        mesh.delete(type='ONLY_FACE')
    in_edit_mode(env, s.ob, action)
    assert len(s.ob.data.polygons) == 16


def b_flipped_face(env):
    p, faces, _ = grid_arrays(8, noise=0.05, seed=3)
    faces[27] = faces[27][::-1]
    ob = link(env, "Flipped face", p, faces)
    return setup(ob=ob)


def fix_recalculate_outside(env, s):
    """Mesh > Normals > Recalculate Outside; then DEC Smooth works"""
    def action(mesh):
        mesh.select_all(action='SELECT')
        mesh.normals_make_consistent(inside=False)
    in_edit_mode(env, s.ob, action)


def fix_degenerate_dissolve(env, s):
    """Mesh > Clean Up > Degenerate Dissolve; then DEC Smooth works"""
    def action(mesh):
        mesh.select_all(action='SELECT')
        mesh.dissolve_degenerate()
    in_edit_mode(env, s.ob, action)


def b_zero_area_sliver(env):
    """A sliver triangle (1, m, 0) folded onto the boundary edge 0-1, m its midpoint: the quad
    next to it runs 0 -> m -> 1, so the mesh is manifold and oriented, but the triangle is flat."""
    p, faces, _ = grid_arrays(4, noise=0.05)
    m = len(p)
    p = np.vstack([p, 0.5 * (p[0] + p[1])])
    faces[0] = [0, m, 1, faces[0][2], faces[0][3]]
    ob = link(env, "Zero-area sliver", p, faces + [[1, m, 0]])
    return setup(ob=ob)


def b_collinear_quad(env):
    p, faces, _ = grid_arrays(4, noise=0.05)
    n = len(p)
    line = np.array([[3.0, 0, 0], [3.5, 0, 0], [4.0, 0, 0], [4.5, 0, 0]])
    ob = link(env, "Collinear quad", np.vstack([p, line]), faces + [[n, n + 1, n + 2, n + 3]])
    return setup(ob=ob)


def b_collinear_vertex(env):
    """A flat grid whose interior edge 30-31 is split at its midpoint: the two faces beside it are
    pentagons with a straight (180 degree) corner."""
    p, faces, _ = grid_arrays(8, jitter=0.2, seed=4)
    m = len(p)
    p = np.vstack([p, 0.5 * (p[30] + p[31])])
    faces = [split_side(f, 30, 31, m) for f in faces]
    assert sum(len(f) == 5 for f in faces) == 2
    ob = link(env, "Straight corner", p, faces)
    return setup([ob], ob=ob, before=positions(env, ob))


def split_side(face, a, b, m):
    """``face`` with vertex m inserted on its side a-b (either direction), if it has that side."""
    n = len(face)
    for i in range(n):
        if {face[i], face[(i + 1) % n]} == {a, b}:
            return face[:i + 1] + [m] + face[i + 1:]
    return face


def c_collinear_vertex(env, s):
    after = positions(env, s.ob)
    h = 2.0 / 8
    assert np.abs(after - s.before).max() < 1e-5 * h
    return "a flat mesh is a fixed point (linear precision): no vertex moves by more than 1e-5 edge lengths"


def b_seam(env):
    """Two halves of a noisy grid with the seam vertices duplicated (coincident, unmerged)."""
    p, faces, _ = grid_arrays(8, noise=0.05, seed=5)
    left = [f for f in faces if max(p[f, 0]) <= 1e-9]
    right = [f for f in faces if min(p[f, 0]) >= -1e-9]
    seam = np.flatnonzero(np.abs(p[:, 0]) < 1e-9)
    copy = {int(v): len(p) + k for k, v in enumerate(seam)}
    right = [[copy.get(v, v) for v in f] for f in right]
    verts = np.vstack([p, p[seam]])
    ob = link(env, "Unmerged seam", verts, left + right)
    return setup([ob], ob=ob, before=positions(env, ob), seam=seam, copy=copy)


def c_seam(env, s):
    count = components_smoothed_separately(env, s)
    after = positions(env, s.ob)
    assert np.array_equal(after[s.seam], after[[s.copy[int(v)] for v in s.seam]])
    return (f"9 coincident vertex pairs on an unmerged seam: {count} components, each smoothed as on its "
            f"own; the seam vertices (boundary, fixed) stay coincident")


def b_zero_length_edge(env):
    p, faces, _ = grid_arrays(8, noise=0.05, seed=6)
    p[31] = p[30]                                     # interior neighbours on top of each other
    ob = link(env, "Zero-length edge", p, faces)
    return setup([ob], ob=ob)


def fix_merge_by_distance(env, s):
    """Mesh > Clean Up > Merge by Distance (the message's suggestion); then DEC Smooth works"""
    def action(mesh):
        mesh.select_all(action='SELECT')
        mesh.remove_doubles()
    in_edit_mode(env, s.ob, action)


def b_non_finite(value, loose=False):
    def build(env):
        p, faces, _ = grid_arrays(4, noise=0.05)
        if loose:
            p = np.vstack([p, [value, 0.0, 0.0]])
            i = len(p) - 1
        else:
            i = 7
            p[i, 1] = value
        ob = link(env, f"Non-finite {value}", p, faces)
        assert not np.isfinite(positions(env, ob)[i]).all()
        return setup(ob=ob)
    return build


def b_scaled(scale):
    def build(env):
        p, faces, _ = grid_arrays(8, noise=0.05, seed=7)
        unit = link(env, "Unit grid", p, faces)
        scaled = link(env, "Scaled grid", p * scale, faces)
        cage = import_obj(env, "spot_control_mesh.obj")
        cage.name = "Unit cage"
        q = positions(env, cage)
        rng = np.random.default_rng(8)
        env.bm.write_positions(cage.data, q + 0.01 * rng.standard_normal(q.shape))
        cage_scaled = cage.copy()
        cage_scaled.data = cage.data.copy()
        cage_scaled.name = "Scaled cage"
        env.bpy.context.scene.collection.objects.link(cage_scaled)
        env.bm.write_positions(cage_scaled.data, positions(env, cage) * scale)
        select_only(env, unit, scaled, cage, cage_scaled)
        return setup([unit, scaled, cage, cage_scaled], pairs=[(unit, scaled), (cage, cage_scaled)], scale=scale)
    return build


def c_scaled(env, s):
    worst = 0.0
    for unit, scaled in s.pairs:
        u, v = positions(env, unit), positions(env, scaled) / s.scale
        assert not np.array_equal(u, s.before_positions[unit.name])
        worst = max(worst, np.abs(u - v).max() / spread(u))
    assert worst < 1e-5
    return (f"scale-invariant: result / {s.scale:g} = unit-scale result (open grid and closed cage), "
            f"max difference {worst:.1e} of the size")


def b_strip(env):
    p, faces, _ = grid_arrays(8, 1, size=4.0)
    p[:, 2] = 0.1 * np.random.default_rng(9).standard_normal(len(p))
    ob = link(env, "Strip", p, faces)
    return setup([ob], ob=ob, before=positions(env, ob))


def edge_length(env, ob, p):
    e = env.bm.read_edges(ob.data)
    return float(np.linalg.norm(p[e[:, 1]] - p[e[:, 0]], axis=1).sum())


def c_flattens(env, s):
    after = positions(env, s.ob)
    assert np.isfinite(after).all()
    assert edge_length(env, s.ob, after) < edge_length(env, s.ob, s.before)
    z0, z1 = np.std(s.before[:, 2]), np.std(after[:, 2])
    assert z1 < 0.5 * z0
    assert 0.9 < spread(after) / spread(s.before) < 1.1
    return (f"finite; the z noise drops from {z0:.3f} to {z1:.3f} RMS, total edge length shrinks, the "
            f"size stays within 10 %")


def b_annulus(env):
    k = 16
    t = 2 * np.pi * np.arange(k) / k
    rng = np.random.default_rng(10)
    inner = np.stack([np.cos(t), np.sin(t), 0.05 * rng.standard_normal(k)], axis=1)
    outer = np.stack([1.5 * np.cos(t), 1.5 * np.sin(t), 0.05 * rng.standard_normal(k)], axis=1)
    faces = [[i, (i + 1) % k, k + (i + 1) % k, k + i] for i in range(k)]
    ob = link(env, "Annulus", np.vstack([inner, outer]), faces)
    return setup([ob], ob=ob, before=positions(env, ob))


def b_all_pinned(env):
    ob, _ = grid(env, "All pinned")
    group = ob.vertex_groups.new(name="pin")
    group.add(list(range(len(ob.data.vertices))), 1.0, 'REPLACE')
    return setup()


def b_plain_grid(env, name="Grid", **kwargs):
    ob, boundary = grid(env, name, **kwargs)
    return setup([ob], ob=ob, boundary=boundary, before=positions(env, ob),
                 expected=flow(env, positions(env, ob), csr(env, ob)))


def c_identical(env, s):
    assert np.array_equal(positions(env, s.ob), s.before)
    return "positions bit-identical (every snapshot entry identical)"


def c_flattened(env, s):
    after = positions(env, s.ob)
    assert np.array_equal(after[s.boundary], s.before[s.boundary])
    assert np.abs(after[:, 2]).max() < 1e-5
    return "boundary fixed; the interior reaches the steady state, the flat membrane (|z| < 1e-5)"


def b_cage(env, noise=0.02):
    ob = import_obj(env, "spot_control_mesh.obj")
    q = positions(env, ob)
    env.bm.write_positions(ob.data, q + noise * np.random.default_rng(11).standard_normal(q.shape))
    return setup([ob], ob=ob, before=positions(env, ob))


def b_forced(kind):
    """Patch the add-on's core so that it fails the way a real breakdown would: the solver gives
    up, a rebuilt step finds a collapsed face, or the flow returns NaN / a blown-up / a collapsed
    result (the operator's own guards)."""
    def build(env):
        s = b_plain_grid(env)
        core = env.core
        real_flow, real_with_vertices = core.mean_curvature_flow, core.PolyMesh.with_vertices

        def no_convergence(*args, **kwargs):
            raise core.solvers.SolverError("the iterative solver did not converge (forced in the test)")

        def degenerate(mesh, vertices):
            raise core.MeshError("face 5 has zero area (forced in the test)", kind="zero_area", faces=5)

        def result(change):
            def patched(*args, **kwargs):
                return change(real_flow(*args, **kwargs))
            return patched

        def nan(v):
            v[3] = np.nan
            return v

        def collapse(v):
            c = v.mean(axis=0)
            return c + 1e-12 * (v - c)

        s.patches = {
            "solver": [(core.smoothing, "solve", no_convergence)],
            "degenerate": [(core.PolyMesh, "with_vertices", degenerate)],
            "nan": [(core, "mean_curvature_flow", result(nan))],
            "blow-up": [(core, "mean_curvature_flow", result(lambda v: 10 * v))],
            "collapse": [(core, "mean_curvature_flow", result(collapse))],
        }[kind]
        s.smoothed = []
        s.real_with_vertices = real_with_vertices
        return s
    return build


def b_tiny_grid(env):
    ob, _ = grid(env, "Tiny grid", n=3)
    return setup([ob], ob=ob, before=positions(env, ob))


def c_capped_iterations(env, s):
    assert np.isfinite(positions(env, s.ob)).all()
    assert "1000 iterations" in s.reports, s.reports
    assert s.seconds < 20, s.seconds
    return (f"Blender clamps Iterations to the property's hard maximum, 1000; ran in {s.seconds:.1f} s "
            f"on 16 vertices (about 2.5 ms per iteration); finite")


def b_non_mesh(env):
    bpy = env.bpy
    empty = bpy.data.objects.new("Empty", None)
    curve_data = bpy.data.curves.new("Curve", 'CURVE')
    curve_data.splines.new('BEZIER').bezier_points.add(2)
    curve = bpy.data.objects.new("Curve", curve_data)
    for ob in (empty, curve):
        bpy.context.scene.collection.objects.link(ob)
    select_only(env, curve, empty)
    return setup()


def b_nothing_selected(env):
    grid(env, "Unselected grid")
    select_only(env)
    return setup()


def b_mesh_and_curve(env):
    s = b_plain_grid(env)
    bpy = env.bpy
    curve_data = bpy.data.curves.new("Curve", 'CURVE')
    curve_data.splines.new('POLY').points.add(3)
    curve = bpy.data.objects.new("Curve", curve_data)
    bpy.context.scene.collection.objects.link(curve)
    select_only(env, curve, s.ob)                      # the curve is active
    return s


def set_vertex_selection(env, ob, selected):
    """Select exactly the vertices in ``selected`` and the edges and faces made of them, the way
    Edit Mode does. (Writing the edge selection with foreach_set right after clearing the vertex
    selection crashed bpy 5.0.1, so this goes through BMesh.)"""
    import bmesh

    select_only(env, ob)
    env.bpy.ops.object.mode_set(mode='EDIT')
    edit = bmesh.from_edit_mesh(ob.data)
    for element in (*edit.faces, *edit.edges, *edit.verts):
        element.select_set(False)
    for v in edit.verts:
        v.select_set(bool(selected[v.index]))
    edit.select_flush(True)
    bmesh.update_edit_mesh(ob.data)
    env.bpy.ops.object.mode_set(mode='OBJECT')


def b_edit_nothing_selected(env):
    ob, _ = grid(env, "Edit grid")
    set_vertex_selection(env, ob, np.zeros(len(ob.data.vertices), dtype=bool))
    return setup(edit_mode=[ob])


def b_edit_half_selected(env):
    ob, boundary = grid(env, "Edit grid")
    p = positions(env, ob)
    selected = p[:, 0] > 0
    set_vertex_selection(env, ob, selected)
    expected = flow(env, p, csr(env, ob), fixed=~selected)
    return setup([ob], ob=ob, selected=selected, before=p, expected=expected, edit_mode=[ob])


def c_edit_half(env, s):
    after = positions(env, s.ob)
    assert np.array_equal(after[~s.selected], s.before[~s.selected])
    np.testing.assert_allclose(after, s.expected, rtol=0, atol=1e-6)
    return "only the selected vertices move, like the core with the rest fixed; Edit Mode restored"


def b_shared_mesh(env):
    s = b_plain_grid(env, "Original")
    twin = s.ob.copy()
    twin.name = "Linked duplicate"
    env.bpy.context.scene.collection.objects.link(twin)
    select_only(env, s.ob, twin)
    s.smoothed = [s.ob, twin]
    return s


def c_smoothed_once(env, s):
    check_matches_core(env, s)
    return "smoothed once (= one run of the core), not once per object"


def b_modifiers(env):
    s = b_plain_grid(env, "With modifiers")
    ob = s.ob
    ob.modifiers.new("Mirror", 'MIRROR')
    ob.modifiers.new("Subdivision", 'SUBSURF').levels = 2
    ob.modifiers.new("Displace", 'DISPLACE').strength = 0.2
    ob.modifiers.new("Smooth", 'SMOOTH')
    return s


def c_modifiers(env, s):
    check_matches_core(env, s)
    dg = env.bpy.context.evaluated_depsgraph_get()
    evaluated = env.bm.read_positions(s.ob.evaluated_get(dg).data)
    assert np.isfinite(evaluated).all() and len(evaluated) > len(s.before)
    return ("the mesh's own data is smoothed (= the core), below the 4 modifiers; the modifier stack is "
            "unchanged and evaluates to finite positions")


def b_shape_keys(env, output='POSITIONS'):
    ob, boundary = grid(env, "Shape keys")
    ob.shape_key_add(name="Basis", from_mix=False)
    bump = ob.shape_key_add(name="Bump", from_mix=False)
    ob.shape_key_add(name="Other", from_mix=False).value = 0.3
    q = env.bm.read_shape_key(bump)
    q[[30, 31, 39, 40], 2] += 0.3
    env.bm.write_shape_key(bump, q)
    bump.value = 1.0
    ob.active_shape_key_index = ob.data.shape_keys.key_blocks.find("Bump")
    expected = flow(env, env.bm.read_shape_key(bump), csr(env, ob))
    if output == 'SHAPE_KEY':
        allow = {ob.name: dict(ignore_attributes=(), ignore_new_shape_keys=True)}
    else:
        allow = {ob.name: dict(ignore_attributes=(), ignore_shape_keys={"Bump"})}
    return setup([ob], ob=ob, expected=expected, allow=allow)


def c_shape_key(env, s):
    got = env.bm.read_shape_key(s.ob.data.shape_keys.key_blocks["Bump"])
    np.testing.assert_allclose(got, s.expected, rtol=0, atol=1e-6)
    return ("only the active shape key 'Bump' changes (= the core on it); Basis, 'Other' and the mesh "
            "positions are untouched")


def c_new_shape_key(env, s):
    keys = s.ob.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "Bump", "Other", "DEC Smooth"]
    np.testing.assert_allclose(env.bm.read_shape_key(keys["DEC Smooth"]), s.expected, rtol=0, atol=1e-6)
    return ("a new key 'DEC Smooth' (= the core on 'Bump') is the only addition; every other key and the "
            "positions are untouched")


def b_fin(env, name="Fin"):
    return link(env, name, [(0, 0, 0), (1, 0, 0), (0.5, 1, 0), (0.5, -1, 0), (0.5, 0, 1)],
                [(0, 1, 2), (1, 0, 3), (0, 1, 4)])


def b_one_bad(env):
    good, _ = grid(env, "Good grid")
    bad = b_fin(env, "Fin")
    select_only(env, good, bad)
    return setup()


# -- real files -------------------------------------------------------------------------------------

def b_file(name, path=None):
    def build(env):
        ob = import_obj(env, name, path)
        return setup([ob], ob=ob, before=positions(env, ob))
    return build


def check_non_manifold_shown(env, s):
    """Select All by Trait > Non Manifold (the hint) selects the edge the message names"""
    ob = s.ob
    a, b = map(int, s.match.group(1, 2))

    def action(mesh):
        mesh.select_mode(type='EDGE')
        mesh.select_all(action='DESELECT')
        mesh.select_non_manifold()
    in_edit_mode(env, ob, action)
    selected = np.zeros(len(ob.data.edges), dtype=bool)
    ob.data.edges.foreach_get("select", selected)
    pairs = {tuple(sorted(e.vertices)) for e, on in zip(ob.data.edges, selected) if on}
    assert (min(a, b), max(a, b)) in pairs
    return "shown"


def components_smoothed_separately(env, s):
    """Each connected component smooths as if it were alone (with the same time step: Time Step is
    relative to the whole mesh's mean edge length), and every one with free vertices moves."""
    after = positions(env, s.ob)
    offsets, corners = csr(env, s.ob)
    faces = np.split(corners, offsets[1:])
    mesh = env.core.PolyMesh.from_csr(s.before, offsets, corners, drop_unused=True)
    count, label = mesh.vertex_components
    assert count > 1
    for c in range(count):
        members = set(mesh.vertex_ids[label == c].tolist())
        part = [list(f) for f in faces if f[0] in members]
        alone = env.core.PolyMesh(s.before, part, drop_unused=True)
        dt = (mesh.mean_edge_length / alone.mean_edge_length) ** 2
        expected = flow(env, s.before, part, dt=dt)
        used = alone.vertex_ids
        # equal within the linear solves' accuracy (the core solves to 1e-4 mean edge lengths)
        np.testing.assert_allclose(after[used], expected[used], rtol=0, atol=2e-4 * mesh.mean_edge_length)
        if (~alone.boundary_vertices).any():
            assert not np.array_equal(after[used], s.before[used]), f"component {c} did not move"
    boundary = mesh.scatter_vertices(mesh.boundary_vertices, fill=False)
    assert np.array_equal(after[boundary], s.before[boundary])
    assert np.isfinite(after).all()
    return count


def c_components(env, s):
    count = components_smoothed_separately(env, s)
    return (f"{count} components, each smoothed as on its own (to the solver's accuracy); open boundaries "
            f"fixed; finite")


def b_bunny(env):
    path = SHARED_MESHES / "stanford-bunny.obj"
    verts, faces = read_obj_arrays(path)
    ob = link(env, "Stanford bunny", verts, faces, decorate=False)
    decorate_mesh(ob)
    used = np.zeros(len(verts), dtype=bool)
    used[np.concatenate(faces)] = True
    return setup([ob], ob=ob, before=positions(env, ob), unused=~used)


def c_bunny(env, s):
    after = positions(env, s.ob)
    assert s.unused.sum() == 1113
    assert np.array_equal(after[s.unused], s.before[s.unused])
    assert np.isfinite(after).all() and not np.array_equal(after, s.before)
    mesh = env.core.PolyMesh.from_csr(s.before, *csr(env, s.ob), drop_unused=True)
    boundary = mesh.scatter_vertices(mesh.boundary_vertices, fill=False)
    assert np.array_equal(after[boundary], s.before[boundary])
    roughness = env.core.roughness
    assert roughness(mesh, after[mesh.vertex_ids]) < roughness(mesh)
    return ("1,113 unused vertices left in place; the 5 holes' boundaries fixed; roughness drops; finite "
            "(Blender's OBJ importer would drop the unused vertices, so the file is built with from_pydata)")


# ---------------------------------------------------------------------------------------- the corpus

_FAILED = r"smoothing failed, nothing was changed \((iteration \d+: )?(" \
          r"the system is singular or ill-conditioned|" \
          r"the iterative solver did not converge|the flow degenerated|the result is [\d.]+ times as large|" \
          r"the flow shrank the mesh too far)"
_INVALID = ("Blender stores it (Mesh.from_pydata does not validate; Blender's own tools never make it); "
            "Mesh.validate() deletes such faces")

CASES = [
    # -- empty and tiny inputs
    Case("empty mesh", "mesh with no vertices, edges or faces", b_empty, NOTHING, "the mesh has no faces"),
    Case("vertices only", "5 vertices, no edges or faces", b_vertices_only, NOTHING, "the mesh has no faces"),
    Case("single face", "one non-planar quad, Fix Boundary on (default)", b_single_face, NOTHING,
         r"all 4 vertices of its faces are fixed \(on an open boundary, with Fix Boundary on\), "
         r"nothing to smooth"),
    Case("single face, free boundary", "one non-planar quad, Fix Boundary off",
         b_single_face, WORKED, props=dict(fix_boundary=False), check=c_single_face_free),
    # -- loose geometry
    Case("isolated vertices", "noisy 8x8 grid + 5 loose vertices (one far away, one on a grid vertex)",
         b_isolated_vertices, WORKED, check=c_isolated_vertices,
         note="repair: loose vertices are not part of the flow and are left in place"),
    Case("loose edges", "noisy 8x8 grid + 6 loose edges (2 between grid vertices, a 4-vertex chain)",
         b_loose_edges, WORKED, check=c_loose_edges, note="repair: loose edges are ignored"),
    # -- invalid faces
    Case("face with a repeated vertex", "grid face 5 = (a, b, b, c, d)", b_repeated_vertex, ERROR,
         r"face 5 repeats vertex \d+ .*validate\(\)", fix=fix_validate,
         note=_INVALID + "; from_pydata also makes a degenerate edge b-b for it"),
    Case("face with 2 vertices", "grid + a 2-corner face (0, 1)", b_two_vertex_face, ERROR,
         r"face 16 has 2 vertices; a face needs at least 3", fix=fix_validate, note=_INVALID),
    Case("corner index out of range", "corner 22 of a grid set to vertex 999 (low-level .corner_vert write)",
         b_index_out_of_range, ERROR, r"face 5 uses vertex index 999, outside 0\.\.24", fix=fix_validate,
         note="Blender stores it (attribute writes are not validated); Mesh.validate() repairs it"),
    Case("duplicate faces", "grid + a second copy of face 6", b_duplicate_faces, ERROR,
         r"faces 6 and 16 use the same vertices .*Interior Faces", fix=fix_interior_faces),
    Case("one flipped face", "noisy 8x8 grid, face 27 wound the other way", b_flipped_face, ERROR,
         r"face 27 is wound opposite to the other 63 faces of its part.*Recalculate Outside",
         fix=fix_recalculate_outside),
    Case("zero-area sliver", "grid + a flat triangle folded onto boundary edge 0-1 (its midpoint split)",
         b_zero_area_sliver, ERROR, r"face 16 has zero area .*Degenerate Dissolve", fix=fix_degenerate_dissolve),
    Case("collinear face", "grid + a separate quad with 4 collinear vertices", b_collinear_quad, ERROR,
         r"face 16 has zero area \(degenerate or collinear vertices \[25, 26, 27, 28\]\)",
         fix=fix_degenerate_dissolve),
    Case("collinear vertices in a face", "flat jittered grid, an interior edge split at its midpoint "
         "(two pentagons with a 180 degree corner)", b_collinear_vertex, WORKED, check=c_collinear_vertex),
    # -- coincident vertices, non-finite coordinates
    Case("coincident vertices (unmerged seam)", "noisy grid cut in two along x = 0, seam vertices duplicated",
         b_seam, WORKED, check=c_seam, note="repair: each component is smoothed separately"),
    Case("coincident vertices (zero-length edge)", "noisy grid, interior vertex 31 moved onto vertex 30",
         b_zero_length_edge, ERROR, r"edge 30-31 has zero length .*Merge by Distance", fix=fix_merge_by_distance,
         note="the default Laplacian divides by edge lengths (some others in the menu do not)"),
    Case("NaN coordinate", "grid vertex 7 at y = NaN", b_non_finite(float("nan")), ERROR,
         r"vertex 7 has a non-finite coordinate \(.*nan.*Spreadsheet"),
    Case("inf coordinate", "grid vertex 7 at y = inf", b_non_finite(float("inf")), ERROR,
         r"vertex 7 has a non-finite coordinate \(.*inf"),
    Case("NaN on a loose vertex", "grid + loose vertex 25 at x = NaN", b_non_finite(float("nan"), loose=True),
         ERROR, r"vertex 25 has a non-finite coordinate", note="refused, not repaired: NaN anywhere is reported"),
    # -- scale
    Case("1e-8 scale", "noisy grid and closed cage at unit size and x 1e-8, all selected",
         b_scaled(1e-8), WORKED, check=c_scaled),
    Case("1e8 scale", "noisy grid and closed cage at unit size and x 1e8, all selected",
         b_scaled(1e8), WORKED, check=c_scaled),
    # -- boundaries and fixed vertices
    Case("1-face-wide strip", "8x1 quad strip with z noise, Fix Boundary on", b_strip, NOTHING,
         r"all 18 vertices of its faces are fixed"),
    Case("1-face-wide strip, free boundary", "8x1 quad strip with z noise, Fix Boundary off", b_strip, WORKED,
         props=dict(fix_boundary=False), check=c_flattens),
    Case("every vertex on the boundary", "ring of 16 quads, 1 face wide, Fix Boundary off", b_annulus, WORKED,
         props=dict(fix_boundary=False), check=c_flattens),
    Case("every vertex pinned", "noisy grid, pin group with weight 1 everywhere", b_all_pinned, NOTHING,
         r"all 81 vertices of its faces are fixed \(on an open boundary, with Fix Boundary on; "
         r"pinned or not selected\)",
         props=dict(pin_group="pin")),
    # -- extreme parameters
    Case("Time Step 0", "noisy grid, time_step=0", b_plain_grid, WORKED, props=dict(time_step=0.0),
         check=c_identical),
    Case("Time Step 1e9, open mesh", "noisy grid with its flat boundary fixed, time_step=1e9", b_plain_grid,
         WORKED, props=dict(time_step=1e9), check=c_flattened),
    Case("Time Step 1e9, closed mesh", "closed noisy cage, time_step=1e9", b_cage, ERROR,
         _FAILED, props=dict(time_step=1e9)),
    Case("Time Step 1e9 + Preserve Volume", "closed noisy cage, time_step=1e9, preserve_volume", b_cage, ERROR,
         _FAILED, props=dict(time_step=1e9, preserve_volume=True)),
    Case("Iterations 0", "noisy grid, iterations=0", b_plain_grid, WORKED, props=dict(iterations=0),
         check=c_identical),
    Case("Iterations 10^4", "4x4-vertex grid, iterations=10000", b_tiny_grid, WORKED,
         props=dict(iterations=10_000), check=c_capped_iterations),
    # -- solver failures
    Case("solver: ill-conditioned system", "noisy grid, PV (stabilised), Fix Boundary off, time_step=1e9",
         b_plain_grid, ERROR, r"the system is singular or ill-conditioned",
         props=dict(laplacian="pv_stable", fix_boundary=False, time_step=1e9)),
    Case("solver: PV, Time Step 1e9", "noisy quad grid, PV Laplacian, Fix Boundary off, time_step=1e9",
         b_plain_grid, ERROR, _FAILED + r".*or the PV stabilised Laplacian",
         props=dict(laplacian="pv", fix_boundary=False, time_step=1e9)),
    Case("solver: no convergence (forced)", "noisy grid; the solver raises SolverError (patched)",
         b_forced("solver"), ERROR, r"smoothing failed, nothing was changed \(iteration 1: the iterative "
                                    r"solver did not converge"),
    Case("solver: flow degenerates (forced)", "noisy grid; the rebuilt mesh of iteration 2 has a zero-area face "
         "(patched)", b_forced("degenerate"), ERROR,
         r"\(iteration 2: the flow degenerated \(face 5 has zero area"),
    Case("solver: NaN result (forced)", "noisy grid; the core returns a NaN (patched)", b_forced("nan"), ERROR,
         r"the result has non-finite positions", note="the operator's own guard: no NaN is ever written"),
    Case("solver: blown-up result (forced)", "noisy grid; the core returns 10 x the result (patched)",
         b_forced("blow-up"), ERROR, r"the result is [\d.]+ times as large as the input: the flow was unstable",
         note="the operator's own guard against unstable steps"),
    Case("solver: collapsed result (forced)", "noisy grid; the core returns the result shrunk 1e12 x (patched)",
         b_forced("collapse"), ERROR, r"the flow shrank the mesh too far: stored in Blender's single precision, "
                                      r"face \d+ has zero area",
         note="the operator's own guard: faces that vanish in float32 are never written"),
    # -- context
    Case("non-mesh objects", "a curve (active) and an empty selected", b_non_mesh, POLL, "Select a mesh object"),
    Case("nothing selected", "a mesh in the scene, nothing selected or active", b_nothing_selected, POLL,
         "Select a mesh object"),
    Case("mesh and curve selected", "noisy grid selected, a curve active", b_mesh_and_curve, WORKED,
         check=check_matches_core),
    Case("Edit Mode, nothing selected", "noisy grid in Edit Mode, no vertex selected", b_edit_nothing_selected,
         NOTHING, "Edit grid: nothing selected"),
    Case("Edit Mode, half selected", "noisy grid in Edit Mode, the x > 0 half selected", b_edit_half_selected,
         WORKED, check=c_edit_half),
    Case("two objects, one mesh", "noisy grid and its linked duplicate, both selected", b_shared_mesh, WORKED,
         check=c_smoothed_once),
    Case("modifiers", "noisy grid with Mirror, Subdivision, Displace and Smooth modifiers", b_modifiers,
         WORKED, check=c_modifiers),
    Case("shape keys", "noisy grid with Basis, 'Bump' (active) and 'Other' keys", b_shape_keys, WORKED,
         check=c_shape_key),
    Case("shape keys, New Shape Key output", "same, output=SHAPE_KEY",
         lambda env: b_shape_keys(env, 'SHAPE_KEY'), WORKED, props=dict(output='SHAPE_KEY'),
         check=c_new_shape_key),
    Case("one bad object among good ones", "noisy grid + a non-manifold fin, both selected", b_one_bad, ERROR,
         r"Fin: cannot smooth this mesh: edge 0-1 is shared by 3 faces"),
    # -- real files
    Case("catmark_fan.obj", "OpenSubdiv fan: quads sharing edges (non-manifold)", b_file("catmark_fan.obj"),
         ERROR, r"edge (\d+)-(\d+) is shared by 3 faces .*not manifold \(4 such edges\).*needs a manifold "
                r"surface; Select > Select All by Trait > Non Manifold shows the edge",
         fix=check_non_manifold_shown),
    Case("moebius.obj", "Moebius strip (non-orientable)", b_file("moebius.obj"), ERROR,
         r"not orientable \(one-sided, like a Moebius strip.*two-sided surface"),
    Case("catmark_nonquads.obj", "OpenSubdiv tri/quad/5-/6-gons, 4 open patches", b_file("catmark_nonquads.obj"),
         WORKED, check=c_components),
    Case("suzanne.obj", "Suzanne: head + 2 eyes (3 components), open eye boundaries", b_file("suzanne.obj"),
         WORKED, check=c_components),
    Case("bilinear_nonplanar.obj", "2 separate non-planar quads, Fix Boundary on",
         b_file("bilinear_nonplanar.obj"), NOTHING, r"all 8 vertices of its faces are fixed"),
    Case("bilinear_nonplanar.obj, free boundary", "2 separate non-planar quads, Fix Boundary off",
         b_file("bilinear_nonplanar.obj"), WORKED, props=dict(fix_boundary=False), check=c_flattens),
    Case("stanford-bunny.obj", "35,947 vertices (1,113 unused), 69,451 triangles, 5 holes (../shared/meshes, "
         "research-only: read in place, never copied)", b_bunny, WORKED, check=c_bunny,
         requires=SHARED_MESHES / "stanford-bunny.obj"),
]
