"""Time one DEC Smooth iteration through the operator on a ~100k-vertex mesh, split into
read / dec / write, plus the optional steps (pin-group read, the Edit Mode round trip).

Mesh: default cube + Subdivision Surface level 7, applied (98,306 vertices, all quads), with
normal noise. Best of ``--repeat`` runs. Headless, BLENDER_USER_RESOURCES in a temp dir.

Run from the repository root:  .venv/bin/python benchmarks/smooth_operator_speed.py [--repeat 3]
"""
import argparse
import importlib
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).absolute().parent.parent
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="dec_bench_user_"))
sys.path.insert(0, str(ROOT / "tests" / "bpy"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from addon_loader import load_addon  # noqa: E402


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--level", type=int, default=7)
    args = parser.parse_args()

    addon = load_addon(ROOT)
    bm = importlib.import_module(addon.__name__ + ".operators.blender_mesh")
    dec = importlib.import_module(addon.__name__ + ".dec")

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    ob = bpy.context.active_object
    modifier = ob.modifiers.new("subdivision", 'SUBSURF')
    modifier.levels = args.level
    bpy.ops.object.modifier_apply(modifier=modifier.name)
    me = ob.data
    p = bm.read_positions(me)
    normals = np.empty(3 * len(p), dtype=np.float32)
    me.vertex_normals.foreach_get("vector", normals)
    h = np.linalg.norm(np.diff(p[bm.read_edges(me)], axis=1), axis=2).mean()
    noisy = p + 0.2 * h * np.random.default_rng(0).standard_normal((len(p), 1)) * normals.reshape(-1, 3)
    group = ob.vertex_groups.new(name="pin")
    group.add(list(range(0, len(p), 10)), 1.0, 'REPLACE')

    def reset():
        bm.write_positions(me, noisy)

    reset()
    positions, faces = bm.read_target_positions(ob), bm.read_faces(me)
    rows = {
        "read (positions + faces)": best(lambda: (bm.read_target_positions(ob), bm.read_faces(me)), args.repeat),
        "dec.mean_curvature_flow, 1 iteration": best(
            lambda: dec.mean_curvature_flow(positions, faces, dt=1.0, iterations=1), args.repeat),
        "write (positions)": best(lambda: bm.write_target_positions(ob, positions), args.repeat),
        "read pin group (per-vertex loop)": best(lambda: bm.read_vertex_group_weights(ob, "pin"), args.repeat),
    }

    def op_object():
        reset()
        bpy.ops.mesh.dec_smooth(iterations=1)

    def op_edit():
        reset()
        bpy.ops.object.mode_set(mode='EDIT')
        bpy.ops.mesh.select_all(action='SELECT')
        t = time.perf_counter()
        bpy.ops.mesh.dec_smooth(iterations=1)
        elapsed = time.perf_counter() - t
        bpy.ops.object.mode_set(mode='OBJECT')
        return elapsed

    rows["operator, Object Mode, 1 iteration (total)"] = best(op_object, args.repeat)
    rows["operator, Edit Mode, all selected, 1 iteration (total)"] = min(op_edit() for _ in range(args.repeat))

    print(f"mesh: {len(me.vertices):,} vertices, {len(me.polygons):,} faces; "
          f"Laplacian {dec.smoothing.DEFAULT_LAPLACIAN}; best of {args.repeat}; {os.cpu_count()} CPUs")
    for name, seconds in rows.items():
        print(f"  {name:<58s} {seconds * 1000:9.1f} ms")


if __name__ == "__main__":
    main()
