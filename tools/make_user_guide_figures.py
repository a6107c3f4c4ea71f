"""Regenerate the pictures of docs/user_guide.md (headless; about a minute on 2 cores).

    .venv/bin/python tools/make_user_guide_figures.py

* ``docs/img/user_guide_panels.png``: the settings of the DEC tab and of both operators, drawn
  with matplotlib from the operators' registered properties (labels, defaults, menu items), so
  it follows the code. A schematic, not a screenshot: the bpy module has no window to grab.
* ``docs/img/user_guide_smooth.png``: a Cycles CPU render (low samples) of the Spot cage,
  subdivided and roughened, then ``bpy.ops.mesh.dec_smooth`` with the default and the paper's
  Laplacian.
* ``docs/img/user_guide_null_mode.png``: what ``mesh.dec_laplacian_report`` stores in
  ``dec_null_mode`` for the paper's PV Laplacian on a quad grid (a spurious null mode).

The add-on is loaded from this checkout; Blender's user folders point at a temporary directory.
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
SCRATCH = tempfile.mkdtemp(prefix="dec_figures_")
atexit.register(shutil.rmtree, SCRATCH, ignore_errors=True)   # registered before bpy: runs after its exit
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(SCRATCH, "user"))
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

import bpy  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

from addon_loader import load_addon  # noqa: E402
from render_setup import aim_camera, light_and_render  # noqa: E402

BG, PANEL, WIDGET, TEXT, DIM, ACCENT = "#303030", "#3d3d3d", "#545454", "#e6e6e6", "#9a9a9a", "#4772b3"


# ------------------------------------------------------------------------------ settings panels

def _rows(op_rna, names):
    rows = []
    for name in names:
        p = op_rna.properties[name]
        if p.type == 'ENUM':
            value = next(i.name for i in p.enum_items if i.identifier == p.default)
            rows.append((p.name, "menu", value))
        elif p.type == 'BOOLEAN':
            rows.append((p.name, "check", p.default))
        elif p.type == 'STRING':
            rows.append((p.name, "field", p.default or ""))
        elif p.type == 'INT':
            rows.append((p.name, "number", f"{p.default}"))
        else:
            rows.append((p.name, "number", f"{p.default:.{max(p.precision, 1)}f}"))
    return rows


def _panel(ax, x0, y0, width, title, rows, buttons=()):
    """Draw a Blender-like panel with its top-left corner at (x0, y0); returns the bottom y."""
    row_h = 0.62
    height = 0.9 + row_h * (len(rows) + len(buttons)) + 0.3
    ax.add_patch(FancyBboxPatch((x0, y0 - height), width, height, boxstyle="round,pad=0,rounding_size=0.15",
                                fc=PANEL, ec="#1e1e1e", lw=1))
    ax.text(x0 + 0.25, y0 - 0.45, "\u25be  " + title, color=TEXT, fontsize=10.5, va="center", weight="bold")
    y = y0 - 0.9
    split = x0 + 0.42 * width
    for label, kind, value in rows:
        yc = y - row_h / 2
        if kind == "check":
            ax.add_patch(FancyBboxPatch((split + 0.1, yc - 0.17), 0.34, 0.34, boxstyle="round,pad=0,rounding_size=0.06",
                                        fc=ACCENT if value else WIDGET, ec="none"))
            if value:
                ax.text(split + 0.27, yc, "\u2713", color="white", fontsize=9, ha="center", va="center")
            ax.text(split + 0.6, yc, label, color=TEXT, fontsize=9.5, va="center")
        else:
            ax.text(split - 0.15, yc, label, color=DIM, fontsize=9.5, ha="right", va="center")
            ax.add_patch(FancyBboxPatch((split, yc - 0.22), x0 + width - 0.2 - split, 0.44,
                                        boxstyle="round,pad=0,rounding_size=0.1",
                                        fc="#282828" if kind == "menu" else WIDGET, ec="none"))
            shown = value if kind != "field" else (value or "")
            ax.text(split + (0.15 if kind != "number" else (x0 + width - 0.2 - split) / 2), yc,
                    shown + ("   \u25be" if kind == "menu" else ""), color=TEXT, fontsize=9.5, va="center",
                    ha="left" if kind != "number" else "center")
        y -= row_h
    for text in buttons:
        yc = y - row_h / 2
        ax.add_patch(FancyBboxPatch((x0 + 0.2, yc - 0.24), width - 0.4, 0.48, boxstyle="round,pad=0,rounding_size=0.1",
                                    fc=WIDGET, ec="none"))
        ax.text(x0 + width / 2, yc, text, color=TEXT, fontsize=9.5, ha="center", va="center")
        y -= row_h
    return y0 - height


def panels_figure(addon):
    smooth = addon.operators.smooth
    report_cls = addon.operators.laplacian_report.MESH_OT_dec_laplacian_report
    smooth_rna = bpy.ops.mesh.dec_smooth.get_rna_type()
    report_rna = bpy.ops.mesh.dec_laplacian_report.get_rna_type()
    smooth_rows = _rows(smooth_rna, smooth.SMOOTHING_PROPERTY_NAMES)
    report_rows = _rows(report_rna, [n for n in report_cls.__annotations__])
    laplacians = [i.name for i in smooth_rna.properties["laplacian"].enum_items]

    fig, ax = plt.subplots(figsize=(11, 5.6), dpi=110)
    fig.patch.set_facecolor(BG)
    ax.set_facecolor(BG)
    ax.set_xlim(0, 22)
    ax.set_ylim(0, 11.2)
    ax.axis("off")
    # the sidebar with its vertical "DEC" tab
    ax.add_patch(FancyBboxPatch((6.95, 0.3), 0.45, 10.3, boxstyle="square,pad=0", fc="#232323", ec="none"))
    for i, tab in enumerate(["Item", "Tool", "View", "DEC"]):
        ax.text(7.17, 10.2 - 1.0 * i, tab, color=TEXT if tab == "DEC" else DIM, rotation=90, fontsize=8.5,
                ha="center", va="top", weight="bold" if tab == "DEC" else None)
    ax.text(0.2, 10.85, "3D Viewport \u203a Sidebar (N) \u203a DEC tab", color=DIM, fontsize=9)
    _panel(ax, 0.2, 10.5, 6.6, "DEC Smooth", smooth_rows, buttons=("Smooth", "Laplacian Report"))
    ax.text(7.8, 10.85, "After a run: Adjust Last Operation (F9 or the bottom-left pop-over)", color=DIM, fontsize=9)
    _panel(ax, 7.8, 10.5, 6.6, "DEC Smooth", smooth_rows)
    bottom = _panel(ax, 15.0, 10.5, 6.8, "DEC Laplacian Report", report_rows)
    ax.text(15.1, bottom - 0.35, "Laplacian menu (both operators):", color=DIM, fontsize=9, va="top")
    for i, name in enumerate(laplacians):
        ax.text(15.3, bottom - 0.85 - 0.42 * i, "\u2022 " + name, color=TEXT, fontsize=9, va="top")
    ax.text(0.2, 0.05, "Schematic drawn by tools/make_user_guide_figures.py from the registered operator properties "
                       "(labels and defaults); Blender's own drawing differs in detail.", color=DIM, fontsize=7.5)
    out = IMG / "user_guide_panels.png"
    fig.savefig(out, facecolor=BG, bbox_inches="tight")
    plt.close(fig)
    return out


# ------------------------------------------------------------------------------ smoothing render

def _positions(me):
    flat = np.empty(3 * len(me.vertices), dtype=np.float32)
    me.attributes["position"].data.foreach_get("vector", flat)
    return flat.reshape(-1, 3).astype(np.float64)


def smooth_render(addon):
    dec = addon.dec
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(ROOT / "tests" / "data" / "spot_control_mesh.obj"))
    base = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = base
    mod = base.modifiers.new("subdiv", 'SUBSURF')
    mod.levels = 2
    bpy.ops.object.modifier_apply(modifier=mod.name)
    me = base.data
    clean = _positions(me)
    mesh = dec.PolyMesh.from_csr(clean, *addon.operators.blender_mesh.read_faces(me))
    normals = np.zeros_like(clean)
    np.add.at(normals, mesh.vertex_ids[mesh.face_vertices], mesh.face_vector_areas[mesh.corner_face])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    rng = np.random.default_rng(0)
    noisy = clean + 0.15 * mesh.mean_edge_length * rng.standard_normal((len(clean), 1)) * normals
    me.attributes["position"].data.foreach_set("vector", noisy.astype(np.float32).ravel())
    me.update()
    for p in me.polygons:
        p.use_smooth = True

    size = np.ptp(noisy, axis=0)
    objects = [(base, "input (noise along the normals)")]
    for i, (lap, label) in enumerate([("pv_stable", None), ("pv", None)], start=1):
        ob = base.copy()
        ob.data = base.data.copy()
        bpy.context.scene.collection.objects.link(ob)
        for o in bpy.context.view_layer.objects:
            o.select_set(o == ob)
        bpy.context.view_layer.objects.active = ob
        bpy.ops.mesh.dec_smooth(laplacian=lap, iterations=3)
        objects.append((ob, f"DEC Smooth, {dec.LAPLACIANS[lap].label}, 3 iterations"))
    gap = 1.1 * size.max()
    for i, (ob, _) in enumerate(objects):
        ob.location = (0, (i - 1) * gap, 0)   # side by side along y, the cow's length (the importer keeps z up)
    bpy.context.view_layer.update()
    world_pts = np.concatenate([np.array([ob.matrix_world @ v.co for v in ob.data.vertices]) for ob, _ in objects])
    lo, hi = world_pts.min(axis=0), world_pts.max(axis=0)
    centre = 0.5 * (lo + hi)

    scene = bpy.context.scene
    mat = bpy.data.materials.new("clay")
    mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.75, 0.72, 0.68, 1)
    mat.node_tree.nodes["Principled BSDF"].inputs["Roughness"].default_value = 0.6
    for ob, _ in objects:
        ob.data.materials.clear()
        ob.data.materials.append(mat)
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = 'ORTHO'
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    d = np.array([1.0, -0.25, 0.3])   # from the cow's left side, a little from the front and above
    d /= np.linalg.norm(d)
    right = np.cross(-d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -d)
    px, py = (world_pts - centre) @ right, (world_pts - centre) @ up
    res = (1200, 460)
    cam_data.ortho_scale = 1.06 * max(np.ptp(px), np.ptp(py) * res[0] / res[1])   # the wider side
    centre = centre + 0.5 * (px.max() + px.min()) * right + 0.5 * (py.max() + py.min()) * up
    aim_camera(scene, cam, centre + 6 * gap * d, -d)
    light_and_render(scene, sun_energy=3.0, sun_rotation=(0.7, 0.2, 0.9), world_color=(0.35, 0.37, 0.4),
                     world_strength=0.8, samples=24, resolution=res)
    tmp = Path(SCRATCH) / "render.png"
    scene.render.filepath = str(tmp)
    bpy.ops.render.render(write_still=True)

    img = plt.imread(tmp)
    fig, ax = plt.subplots(figsize=(12, 4.6), dpi=100)
    ax.imshow(img)
    ax.axis("off")
    w = img.shape[1]
    for i, (_, label) in enumerate(objects):
        ax.text((i + 0.5) * w / 3, img.shape[0] + 18, label, ha="center", va="top", fontsize=10)
    out = IMG / "user_guide_smooth.png"
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


# ------------------------------------------------------------------------------ null mode

def null_mode_figure(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=2.0)
    ob = bpy.context.active_object
    bpy.ops.mesh.dec_laplacian_report(laplacian="pv", store_null_mode=True)
    me = ob.data
    mode = np.empty(len(me.vertices), dtype=np.float32)
    me.attributes[addon.operators.laplacian_report.NULL_MODE_ATTRIBUTE].data.foreach_get("value", mode)
    pos = _positions(me)
    offsets, corners = addon.operators.blender_mesh.read_faces(me)
    fig, ax = plt.subplots(figsize=(6, 4.6), dpi=100)
    polys = [pos[corners[offsets[f]:offsets[f + 1]], :2] for f in range(len(offsets) - 1)]
    ax.add_collection(PolyCollection(polys, facecolors="none", edgecolors="#777", linewidths=0.6))
    sc = ax.scatter(pos[:, 0], pos[:, 1], c=mode, cmap="coolwarm", vmin=-1, vmax=1, s=60, zorder=3)
    fig.colorbar(sc, ax=ax, shrink=0.85, label="dec_null_mode")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("DEC Laplacian Report, PV (paper), 8x8 grid: the stored null mode\n"
                 "L u = 0 although u oscillates, so smoothing with PV never removes it;\n"
                 "PV stabilised and the other Laplacians have no such mode", fontsize=9.5)
    out = IMG / "user_guide_null_mode.png"
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def main():
    start = time.perf_counter()
    addon = load_addon(ROOT)
    for make in (panels_figure, null_mode_figure, smooth_render):
        t = time.perf_counter()
        out = make(addon)
        print(f"wrote {out.relative_to(ROOT)} ({time.perf_counter() - t:.1f} s)")
    print(f"done in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
