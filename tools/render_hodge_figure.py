"""Render the README picture of the Helmholtz-Hodge decomposition (headless Cycles CPU, low samples).

    .venv/bin/python tools/render_hodge_figure.py          # writes docs/img/hodge_torus.png

A quad torus (R = 1, r = 0.5, 64 x 32, dec.primitives.torus) goes through the add-on exactly as a
user would: ``bpy.ops.mesh.dec_hodge_decompose`` with its defaults (the sum of the built-in
fields: rotation about Z + noise gradient + random smooth field, AW11 inner product, vectors per
vertex, arrows on). Three linked duplicates (same mesh data, so the same attributes) get their own
"DEC Arrows" modifier, and the modifier's one "Attribute" field picks what each draws: the input
field (dec_field), dec_exact, dec_coexact and dec_harmonic, all at the input's scale (the
operator's Reference Magnitude), coloured by magnitude. Labels are added with matplotlib.
About 10-25 s on 2 cores.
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
SCRATCH = tempfile.mkdtemp(prefix="dec_hodge_figure_")
atexit.register(shutil.rmtree, SCRATCH, ignore_errors=True)   # registered before bpy: runs after its exit
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(SCRATCH, "user"))
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

import bpy  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from addon_loader import load_addon  # noqa: E402
from render_setup import aim_camera, light_and_render  # noqa: E402

from dec import primitives  # noqa: E402

PANELS = (("dec_field", "input field  X (as ω = X♭)"), ("dec_exact", "exact  dα  (curl-free)"),
          ("dec_coexact", "coexact  δβ  (divergence-free)"), ("dec_harmonic", "harmonic  γ"))
RESOLUTION = (1800, 520)
SAMPLES = 16


def torus_object(name, N=64, M=32):
    m = primitives.torus(N, M)
    me = bpy.data.meshes.new(name)
    offsets = m.face_offsets[:-1]
    me.from_pydata(m.vertices.tolist(), [], [m.face_vertices[a:b].tolist()
                                             for a, b in zip(offsets, m.face_offsets[1:])])
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def render(addon, out):
    arrows = addon.operators.hodge_arrows
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    ob = torus_object("torus")
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    bpy.ops.mesh.dec_hodge_decompose(arrow_component='FIELD')
    clay = bpy.data.materials.new("clay")
    clay.use_nodes = True
    bsdf = clay.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.42, 0.42, 0.45, 1)
    bsdf.inputs["Roughness"].default_value = 0.7
    ob.data.materials.append(clay)
    settings = arrows.modifier_inputs(ob.modifiers[arrows.MODIFIER_NAME])
    objects = [ob]
    for _ in PANELS[1:]:
        copy = ob.copy()                      # shares the mesh, so the same attributes
        scene.collection.objects.link(copy)
        objects.append(copy)
    gap = 3.4
    for i, (o, (attr, _)) in enumerate(zip(objects, PANELS)):
        o.location = ((i - 1.5) * gap, 0.0, 0.0)
        arrows.ensure_modifier(o, **dict(settings, Attribute=attr, Fraction=0.3, Thickness=1.3,
                                         Scale=1.6 * settings["Scale"] / np.sqrt(0.3)))
        o.data.polygons.foreach_set("use_smooth", [True] * len(o.data.polygons))

    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = 'ORTHO'
    cam_data.ortho_scale = 4 * gap * 1.0
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    d = np.array([0.0, -0.9, 1.0])
    d /= np.linalg.norm(d)
    aim_camera(scene, cam, 20 * d, -d)
    light_and_render(scene, sun_energy=3.5, sun_rotation=(0.5, 0.3, 0.6), world_color=(0.9, 0.9, 0.92),
                     world_strength=0.6, samples=SAMPLES, resolution=RESOLUTION)
    tmp = Path(SCRATCH) / "render.png"
    scene.render.filepath = str(tmp)
    bpy.ops.render.render(write_still=True)

    img = plt.imread(tmp)
    h, w = img.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100, h / 100 + 0.5), dpi=100)
    ax.imshow(img)
    ax.axis("off")
    for i, (_, label) in enumerate(PANELS):
        ax.text((i + 0.5) * w / 4, h + 12, label, ha="center", va="top", fontsize=13)
    ax.set_title("mesh.dec_hodge_decompose on a 64 × 32 quad torus: X = rotation + noise gradient + "
                 "random field;  arrows: the DEC Arrows modifier, colour = length", fontsize=12)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def main():
    start = time.perf_counter()
    addon = load_addon(ROOT)
    IMG.mkdir(parents=True, exist_ok=True)
    out = render(addon, IMG / "hodge_torus.png")
    print(f"wrote {out.relative_to(ROOT)} ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
