"""Render the README pictures of the curvature tools (matplotlib only, no Blender or GPU needed).

    .venv/bin/python tools/render_figures.py          # writes docs/img/curvature_cage.png and
                                                      #        docs/img/curve_smoothing.png

* curvature_cage.png: the Spot control cage (tests/data/spot_control_mesh.obj) coloured by the
  values mesh.dec_curvature stores, ``dec_gaussian`` (angle defect per unit area) and ``dec_mean``
  (H = (k1 + k2)/2 from the PV Laplacian), on a diverging map (blue < 0 < red) clipped at the 95th
  percentile of |value|, as the operator's colour attribute is. Each face is drawn as its corner
  regions (vertex, edge midpoints, centroid), each in its vertex's colour.
* curve_smoothing.png: a noisy closed curve before and after the position flow (bending energy,
  seed 003) and the isometric flow in curvature space, with the measured roundness and length.
"""
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from dec import curvature as C  # noqa: E402
from dec import curves as K  # noqa: E402
from dec.io import read_obj  # noqa: E402

IMG = os.path.join(ROOT, "docs", "img")
POSITION_STEPS = 3000
SHORTENING_STEPS = 300


def corner_regions(mesh):
    """(n_corners, 4, 3) quads (x_v, midpoint to next, centroid, midpoint to previous) per corner."""
    x = mesh.vertices[mesh.face_vertices]
    nxt = mesh.vertices[mesh.face_vertices[mesh.corner_next]]
    prev_corner = np.empty_like(mesh.corner_next)
    prev_corner[mesh.corner_next] = np.arange(mesh.n_corners)
    prv = mesh.vertices[mesh.face_vertices[prev_corner]]
    c = mesh.face_centroids[mesh.corner_face]
    return np.stack([x, 0.5 * (x + nxt), c, 0.5 * (x + prv)], axis=1)


def draw_field(ax, mesh, values, title, view, percentile=95):
    regions = corner_regions(mesh)
    v = values[mesh.face_vertices]
    limit = np.percentile(np.abs(values[np.isfinite(values)]), percentile)
    norm = matplotlib.colors.Normalize(-limit, limit)
    cmap = matplotlib.colormaps["RdBu_r"]
    # a little Lambert shading so the shape reads: darken by the face normal's angle to the light
    light = np.array([0.3, -0.6, 0.75])
    light /= np.linalg.norm(light)
    shade = 0.8 + 0.2 * np.clip(mesh.face_normals[mesh.corner_face] @ light, 0, 1)
    colours = cmap(norm(v))
    colours[:, :3] *= shade[:, None]
    ax.add_collection3d(Poly3DCollection(regions, facecolors=colours, edgecolors="none", linewidths=0))
    # the cage's own edges on top
    segs = mesh.vertices[mesh.edges]
    from mpl_toolkits.mplot3d.art3d import Line3DCollection
    ax.add_collection3d(Line3DCollection(segs, colors=(0.1, 0.1, 0.1, 0.5), linewidths=0.4))
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo).max()
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(**view)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)
    sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    plt.colorbar(sm, ax=ax, shrink=0.6, pad=0.0)


def curvature_cage(path):
    mesh = read_obj(os.path.join(ROOT, "tests", "data", "spot_control_mesh.obj"))
    k = C.gaussian(mesh).pointwise
    h = C.mean(mesh).pointwise
    gb = C.gauss_bonnet(mesh)
    fig = plt.figure(figsize=(11, 5.2), dpi=100)
    view = {"elev": 20, "azim": 40, "vertical_axis": "y"}
    for i, (values, title, pct) in enumerate([
            (k, "dec_gaussian: angle defect per area (clipped at the 75th percentile)", 75),
            (h, "dec_mean: H = (κ1 + κ2)/2 from Δ0 (PV), clipped at the 95th", 95)]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        draw_field(ax, mesh, values, title, view, pct)
    fig.text(0.5, 0.03, f"Spot control cage ({mesh.n_vertices} vertices; triangles, quads, pentagons): "
             f"ΣK = {gb['total_curvature']:.2f} vs 2πχ = {gb['two_pi_chi']:.2f}; the difference is "
             f"the faces' non-planarity, Σδ_f = {gb['non_planarity']:.2f} over "
             f"{gb['non_planar_faces']} skew faces", ha="center", fontsize=9)
    fig.subplots_adjust(left=0, right=0.97, top=0.95, bottom=0.06, wspace=0.05)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def noisy_curve(n=150, seed=7):
    t = 2 * np.pi * np.arange(n) / n
    rng = np.random.default_rng(seed)
    r = 1 + 0.25 * np.cos(3 * t) + 0.1 * np.sin(5 * t) + 0.03 * rng.standard_normal(n)
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def roundness(x):
    d = np.linalg.norm(x - x.mean(axis=0), axis=1)
    return d.std() / d.mean()


def curve_smoothing(path):
    x = noisy_curve()
    positions = x
    for _ in range(POSITION_STEPS):             # bending flow: each step 0.9 x the stable step
        positions = K.curvature_flow(positions, 0.9 * K.stable_time_step(positions), 1)
    shortened, t_short = x, 0.0
    for _ in range(SHORTENING_STEPS):
        dt = 0.9 * K.stable_time_step(shortened, flow="shortening")
        shortened, t_short = K.curvature_flow(shortened, dt, 1, flow="shortening"), t_short + dt
    iso_steps = [x]
    for _ in range(3):
        iso_steps.append(K.isometric_curvature_flow(iso_steps[-1], 0.1, 2))
    iso = K.isometric_curvature_flow(x, 0.25, 20)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8), dpi=110)
    for ax in axes:
        ax.plot(*np.vstack([x, x[:1]]).T, color="0.6", lw=1, label="input")
        ax.set_aspect("equal")
        ax.set_axis_off()
    ax = axes[0]
    ax.plot(*np.vstack([positions, positions[:1]]).T, color="tab:red", lw=1.6,
            label="curvature flow on positions")
    ax.plot(*np.vstack([shortened, shortened[:1]]).T, color="tab:orange", lw=1, ls="--",
            label=f"curve shortening (κN), {SHORTENING_STEPS} stable steps (t = {t_short:.3f}): shrinks")
    ax.set_title(f"Curvature flow on positions (E = Σφ²/L), {POSITION_STEPS} stable steps\n"
                 f"energy {K.bending_energy(x):.0f} → {K.bending_energy(positions):.1f}, "
                 f"length {K.length(x):.2f} → {K.length(positions):.2f}", fontsize=9)
    ax = axes[1]
    for i, y in enumerate(iso_steps[1:], 1):
        ax.plot(*np.vstack([y, y[:1]]).T, color=plt.cm.Blues(0.3 + 0.15 * i), lw=0.8)
    ax.plot([], [], color=plt.cm.Blues(0.6), lw=0.8, label="after 2, 4, 6 steps of dt = 0.1")
    ax.plot(*np.vstack([iso, iso[:1]]).T, color="tab:blue", lw=1.6, label="20 steps of dt = 0.25")
    err = np.abs(K.edge_lengths(iso) / K.edge_lengths(x) - 1).max()
    ax.set_title(f"Isometric flow in curvature space (κ̇ = −2κ, 3 constraints)\n"
                 f"roundness {roundness(x):.3f} → {roundness(iso):.4f}, every edge length kept "
                 f"to {err:.0e}", fontsize=9)
    for ax in axes:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main():
    os.makedirs(IMG, exist_ok=True)
    curvature_cage(os.path.join(IMG, "curvature_cage.png"))
    curve_smoothing(os.path.join(IMG, "curve_smoothing.png"))
    print("wrote", os.path.join(IMG, "curvature_cage.png"), "and", os.path.join(IMG, "curve_smoothing.png"))


if __name__ == "__main__":
    main()
