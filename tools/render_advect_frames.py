"""Render the README frames of DEC Lie Advection (headless Cycles CPU, low samples).

    .venv/bin/python tools/render_advect_frames.py          # writes docs/img/advect_frames.png

What a user would do, through the operators: a quad torus (96 x 48, R = 1, r = 0.5) gets a colour
pattern (a soft checkerboard in the two angles, point FLOAT_COLOR "Col"); ``mesh.dec_hodge_decompose``
splits a random smooth field (seed 3) and writes its divergence-free part ``dec_coexact``;
``mesh.dec_advect`` carries the colours along it (Flow "Divergence-free", RK4). The four frames are
rendered from the baked animation, nothing else: the hidden carrier's keyed shape keys and the
"DEC Advect" Geometry Nodes modifier feed the "DEC Advected" material, as in any saved .blend.
Labels are added with matplotlib. About a minute on 2 cores.

Why a torus: on a UV sphere the discrete L_X of a flow across the poles has modes that grow like
e^(9 t) or faster (the pole fans; docs/bench_advect.md), and the bake blows up; on this regular
torus the fastest growth rate is about 0.24, harmless over the baked time.
"""

import atexit
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).absolute().parent.parent
IMG = ROOT / "docs" / "img"
SCRATCH = tempfile.mkdtemp(prefix="dec_advect_figure_")
atexit.register(shutil.rmtree, SCRATCH, ignore_errors=True)   # registered before bpy: runs after its exit
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(SCRATCH, "user"))
sys.path.insert(0, str(ROOT / "tools"))

import bpy  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from addon_loader import load_addon  # noqa: E402
from render_setup import aim_camera, light_and_render  # noqa: E402

FRAMES = 61                 # baked frames 1..61
STEPS_PER_FRAME = 4
SHOWN = (1, 21, 41, 61)
SIZE = 560                  # pixels per frame
SAMPLES = 16


def pattern(p):
    """A soft checkerboard, 12 cells around the axis and 6 around the tube, orange / teal."""
    u = np.arctan2(p[:, 1], p[:, 0])
    v = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]) - 1.0)
    s = np.tanh(3 * np.sin(6 * u)) * np.tanh(3 * np.sin(3 * v))
    a, b = np.array([0.95, 0.35, 0.05]), np.array([0.02, 0.45, 0.55])
    w = (0.5 + 0.5 * s)[:, None]
    rgb = w * a + (1 - w) * b
    return np.concatenate([rgb, np.ones((len(p), 1))], axis=1)


def scene_setup(scene):
    cam_data = bpy.data.cameras.new("cam")
    cam_data.lens = 70
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    d = np.array([0.3, -1.0, 1.1])
    d /= np.linalg.norm(d)
    aim_camera(scene, cam, 7.0 * d, -d)
    light_and_render(scene, sun_energy=3.0, sun_rotation=(0.6, 0.2, 0.9), world_color=(1.0, 1.0, 1.0),
                     world_strength=0.9, samples=SAMPLES, resolution=(SIZE, SIZE))


def render(addon, out):
    bm = addon.operators.blender_mesh
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_torus_add(major_segments=96, minor_segments=48, major_radius=1.0, minor_radius=0.5)
    ob = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    bm.write_point_color_attribute(ob.data, "Col", pattern(bm.read_positions(ob.data)))
    bpy.ops.mesh.dec_hodge_decompose(source='RANDOM', seed=3, arrows=False)
    X = bm.read_vector_attribute(ob.data, "dec_coexact")[1]
    rms = float(np.sqrt(np.mean(np.sum(X * X, axis=1))))
    total_time = 1.5 / rms                      # carries a point about 1.5 units on average
    dt = total_time / ((FRAMES - 1) * STEPS_PER_FRAME)
    start = time.perf_counter()
    bpy.ops.mesh.dec_advect(target="COLOR:Col", flow='COEXACT', frame_start=1, frame_end=FRAMES,
                            steps_per_frame=STEPS_PER_FRAME, dt=dt, scheme='RK4')
    bake = time.perf_counter() - start
    scene_setup(scene)
    images = []
    for f in SHOWN:
        scene.frame_set(f)
        path = Path(SCRATCH) / f"frame_{f:03d}.png"
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        images.append(plt.imread(path))
    fig, axes = plt.subplots(1, len(SHOWN), figsize=(3.2 * len(SHOWN), 3.6), dpi=110)
    for ax, img, f in zip(axes, images, SHOWN):
        ax.imshow(img)
        ax.axis("off")
        ax.set_title(f"frame {f}  (t = {(f - 1) * STEPS_PER_FRAME * dt:.2f})", fontsize=11)
    fig.suptitle(f"mesh.dec_advect: a colour checkerboard carried along the divergence-free part of a random "
                 f"field\n(quad torus, {len(ob.data.vertices):,} vertices, RK4, {FRAMES} frames baked in "
                 f"{bake:.1f} s; Cycles render of the baked animation)", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def main():
    start = time.perf_counter()
    addon = load_addon(ROOT)
    IMG.mkdir(parents=True, exist_ok=True)
    out = render(addon, IMG / "advect_frames.png")
    print(f"wrote {out.relative_to(ROOT)} ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
