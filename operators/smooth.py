"""DEC Smooth: implicit mean-curvature flow (``dec.mean_curvature_flow``) on Blender meshes.

Thin glue: read flat arrays (blender_mesh) -> call the core -> write back. Behaviour an artist
relies on, and why:

* Every selected mesh object (and the active one) is smoothed; objects sharing one mesh are
  smoothed once. The mesh's own data is smoothed, in local space, before modifiers.
* Edit Mode: only the selected vertices move; the rest are fixed. The operator leaves Edit Mode,
  works on the mesh data and re-enters Edit Mode with the same objects, because the mesh data
  is the only place with array access (a BMesh has none) and Blender itself syncs the edit mesh
  when it leaves and re-enters Edit Mode (shape keys included).
* Shape keys: a mesh with shape keys gets its ACTIVE key smoothed (see blender_mesh).
* Pin group: vertices with weight >= 0.5 in that vertex group are fixed (weight 1 = pinned,
  0 = free; the flow is a linear solve with hard constraints, so a weight cannot pin partly).
* Preserve Volume needs a closed surface; an open mesh is smoothed without it and a warning
  says so (one open object must not block a multi-object run).
* All-or-nothing: every object is computed first and written only when all succeeded, so a
  failure (reported as an ERROR naming the object and the offending face/edge/vertex) leaves
  every mesh exactly as it was.
"""

import time
import traceback

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from .. import dec
from . import blender_mesh

#: Vertices at or above this weight in the pin group do not move.
PIN_WEIGHT_THRESHOLD = 0.5

#: Where in Blender to fix the mesh problems the core reports (matched in its MeshError text; an
#: unmatched message simply gets no hint).
MESH_ERROR_HINTS = (
    ("orientation", "Mesh > Normals > Recalculate Outside fixes flipped faces"),
    ("not manifold", "Select > Select All by Trait > Non Manifold finds the offending edges"),
    ("zero area", "Mesh > Clean Up > Degenerate Dissolve removes degenerate faces"),
    ("repeats vertex", "Mesh > Clean Up > Merge by Distance may fix it"),
    ("(a duplicated face)", "delete one of the two faces in Edit Mode"),
)

#: Name given to the shape key that Output "New Shape Key" creates (Blender adds .001, ... on clashes).
SHAPE_KEY_NAME = "DEC Smooth"


def laplacian_enum_items():
    """EnumProperty items for every entry of the core's Laplacian registry, in registry order."""
    return [(name, entry.label, entry.description) for name, entry in dec.LAPLACIANS.items()]


def smoothing_properties():
    """Fresh definitions of the smoothing settings, shared by the operator (redo panel) and the
    sidebar's scene settings so both always offer the same options with the same defaults."""
    items = laplacian_enum_items()
    names = [item[0] for item in items]
    default = dec.smoothing.DEFAULT_LAPLACIAN
    return {
        "laplacian": EnumProperty(
            name="Laplacian", items=items, default=default if default in names else names[0],
            description="Discrete Laplacian that drives the flow"),
        "time_step": FloatProperty(
            name="Time Step", default=1.0, min=0.0, soft_max=100.0, step=10, precision=3,
            description="Implicit time step, relative to the mean edge length squared "
                        "(scale-free: 1 diffuses about one edge length per iteration at any object size)"),
        "iterations": IntProperty(
            name="Iterations", default=3, min=0, soft_max=100,
            description="Number of implicit smoothing steps"),
        "fix_boundary": BoolProperty(
            name="Fix Boundary", default=True,
            description="Keep the vertices on open boundaries where they are"),
        "pin_group": StringProperty(
            name="Pin Group", default="",
            description=f"Vertex group of vertices that stay in place "
                        f"(weight {PIN_WEIGHT_THRESHOLD:g} or more pins a vertex)"),
        "preserve_volume": BoolProperty(
            name="Preserve Volume", default=False,
            description="After each step, scale the moving vertices about their centre to restore "
                        "the enclosed volume (closed meshes only: open meshes are smoothed without it)"),
        "rebuild": BoolProperty(
            name="Rebuild", default=True,
            description="Rebuild the Laplacian every iteration (true curvature flow); off reuses "
                        "the first one, which is faster but keeps following the original shape"),
        "output": EnumProperty(
            name="Output", default='POSITIONS',
            items=[('POSITIONS', "Positions", "Move the vertices"),
                   ('SHAPE_KEY', "New Shape Key",
                    "Store the result as a new shape key (relative to the active one) and leave "
                    "the mesh as it is")],
            description="Where the smoothed positions go"),
    }


#: The names of the smoothing settings, in display order.
SMOOTHING_PROPERTY_NAMES = tuple(smoothing_properties())


def define_smoothing_properties(cls):
    """Attach the smoothing settings to ``cls``; call right before ``register_class`` so the
    Laplacian menu lists the registry as it is at register time (no operator change needed)."""
    cls.__annotations__ = smoothing_properties()


def draw_smoothing_properties(layout, props, ob):
    """Draw the settings of ``props`` (operator or scene settings); the pin group is searched in
    the vertex groups of ``ob`` (the active object) when it is a mesh."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "laplacian")
    col.prop(props, "time_step")
    col.prop(props, "iterations")
    col.separator()
    col.prop(props, "fix_boundary")
    if ob is not None and ob.type == 'MESH':
        col.prop_search(props, "pin_group", ob, "vertex_groups")
    else:
        col.prop(props, "pin_group")
    col.prop(props, "preserve_volume")
    col.prop(props, "rebuild")
    col.separator()
    col.prop(props, "output")


def target_objects(context):
    """The mesh objects to smooth, one per mesh data-block, the active object first."""
    if context.mode == 'EDIT_MESH':
        candidates = list(getattr(context, "objects_in_mode_unique_data", None) or [])
    else:
        candidates = list(getattr(context, "selected_editable_objects", None) or [])
        active = context.active_object
        if active is not None and active not in candidates and active.data is not None \
                and getattr(active.data, "is_editable", active.data.library is None):
            candidates.insert(0, active)
    active = context.active_object
    candidates.sort(key=lambda ob: ob != active)   # stable: active first, the rest in order
    seen, objects = set(), []
    for ob in candidates:
        if ob.type == 'MESH' and ob.data.as_pointer() not in seen:
            seen.add(ob.data.as_pointer())
            objects.append(ob)
    return objects


class _Job:
    """One object's smoothing problem: the input arrays, then the result."""

    def __init__(self, ob, positions, faces, fixed, preserve_volume):
        self.ob, self.positions, self.faces = ob, positions, faces
        self.fixed, self.preserve_volume = fixed, preserve_volume
        self.result = None


class MESH_OT_dec_smooth(bpy.types.Operator):
    """Smooth the mesh by implicit mean-curvature flow with a polygon (DEC) Laplacian. \
In Edit Mode only the selected vertices move"""

    bl_idname = "mesh.dec_smooth"
    bl_label = "DEC Smooth"
    bl_options = {'REGISTER', 'UNDO'}

    # The properties come from smoothing_properties(), attached by define_smoothing_properties()
    # at register time.
    __annotations__ = smoothing_properties()

    @classmethod
    def poll(cls, context):
        if context.mode not in {'OBJECT', 'EDIT_MESH'}:
            cls.poll_message_set("Works in Object Mode and mesh Edit Mode")
            return False
        if not target_objects(context):
            cls.poll_message_set("Select a mesh object")
            return False
        return True

    def draw(self, context):
        draw_smoothing_properties(self.layout, self, context.active_object)

    def execute(self, context):
        start = time.perf_counter()
        objects = target_objects(context)
        in_edit_mode = context.mode == 'EDIT_MESH'
        if in_edit_mode:
            edit_objects, active = list(context.objects_in_mode), context.active_object
            bpy.ops.object.mode_set(mode='OBJECT')   # syncs every edit mesh into its mesh data
        try:
            return self._smooth(context, objects, in_edit_mode, start)
        finally:
            if in_edit_mode:
                _enter_edit_mode(context, edit_objects, active)

    # ------------------------------------------------------------------------------------------

    def _smooth(self, context, objects, in_edit_mode, start):
        jobs = [job for job in (self._prepare(ob, in_edit_mode) for ob in objects) if job is not None]
        if not jobs:
            return {'CANCELLED'}     # the reasons were reported by _prepare
        if not self._compute(context, jobs):
            return {'CANCELLED'}
        for job in jobs:
            if self.output == 'SHAPE_KEY':
                blender_mesh.add_shape_key(job.ob, SHAPE_KEY_NAME, job.result)
            else:
                blender_mesh.write_target_positions(job.ob, job.result)
        self._report_summary(jobs, time.perf_counter() - start)
        return {'FINISHED'}

    def _prepare(self, ob, in_edit_mode):
        """Read one object's arrays; None (with a warning) when there is nothing to smooth."""
        me = ob.data
        if not me.polygons:
            self.report({'WARNING'}, f"{ob.name}: the mesh has no faces, skipped")
            return None
        fixed = np.zeros(len(me.vertices), dtype=bool)
        if in_edit_mode:
            selected = blender_mesh.read_vertex_selection(me)
            if not selected.any():
                self.report({'WARNING'}, f"{ob.name}: nothing selected")
                return None
            fixed |= ~selected
        if self.pin_group:
            weights = blender_mesh.read_vertex_group_weights(ob, self.pin_group)
            if weights is None:
                self.report({'WARNING'}, f"{ob.name}: no vertex group '{self.pin_group}', nothing pinned")
            else:
                fixed |= weights >= PIN_WEIGHT_THRESHOLD
        preserve_volume = self.preserve_volume
        if preserve_volume and blender_mesh.has_boundary(me):
            self.report({'WARNING'}, f"{ob.name}: Preserve Volume needs a closed mesh; "
                                     f"this one is open, smoothed without it")
            preserve_volume = False
        return _Job(ob, blender_mesh.read_target_positions(ob), blender_mesh.read_faces(me),
                    fixed, preserve_volume)

    def _compute(self, context, jobs):
        """Run the flow on every job; False (after an ERROR report) when one failed."""
        wm = context.window_manager
        total = max(1, self.iterations * len(jobs))
        wm.progress_begin(0, total)
        try:
            for index, job in enumerate(jobs):
                done_before = index * self.iterations
                try:
                    job.result = dec.mean_curvature_flow(
                        job.positions, job.faces, dt=self.time_step, iterations=self.iterations,
                        laplacian=self.laplacian, fixed=job.fixed, fix_boundary=self.fix_boundary,
                        rebuild=self.rebuild, preserve_volume=job.preserve_volume,
                        progress=lambda i, n, base=done_before: wm.progress_update(base + i))
                except dec.MeshError as exc:
                    hint = next((h for key, h in MESH_ERROR_HINTS if key in str(exc)), None)
                    self.report({'ERROR'}, f"{job.ob.name}: cannot smooth this mesh: {exc}"
                                           + (f". {hint}" if hint else ""))
                    return False
                except (dec.SmoothingError, dec.SolverError) as exc:
                    self.report({'ERROR'}, f"{job.ob.name}: smoothing failed ({exc}); "
                                           f"try a smaller Time Step or fewer Iterations")
                    return False
                except ValueError as exc:
                    self.report({'ERROR'}, f"{job.ob.name}: {exc}")
                    return False
                except Exception as exc:      # a bug: explain in the UI, keep the trace on the console
                    traceback.print_exc()
                    self.report({'ERROR'}, f"{job.ob.name}: internal error, nothing was changed "
                                           f"({type(exc).__name__}: {exc})")
                    return False
        finally:
            wm.progress_end()
        return True

    def _report_summary(self, jobs, seconds):
        """INFO: what was done, and how far vertices moved in units of the mesh's mean edge length."""
        n_vertices = moved = 0
        max_move = sum_move = 0.0
        for job in jobs:
            edges = blender_mesh.read_edges(job.ob.data)
            lengths = np.linalg.norm(job.positions[edges[:, 1]] - job.positions[edges[:, 0]], axis=1)
            mean_edge = lengths.mean() if lengths.size else 1.0
            # float32 is what Blender stores: a vertex moved iff its stored position changed.
            delta = job.result.astype(np.float32) - job.positions.astype(np.float32)
            distance = np.linalg.norm(delta.astype(np.float64), axis=1) / (mean_edge or 1.0)
            n_vertices += len(distance)
            moving = distance > 0
            moved += int(moving.sum())
            sum_move += float(distance[moving].sum())
            max_move = max(max_move, float(distance.max(initial=0.0)))
        where = "new shape key" if self.output == 'SHAPE_KEY' else "positions"
        mean_move = sum_move / moved if moved else 0.0
        self.report({'INFO'},
                    f"DEC Smooth: {len(jobs)} object{'s' * (len(jobs) != 1)}, {n_vertices:,} vertices, "
                    f"{self.iterations} iteration{'s' * (self.iterations != 1)} in {seconds:.2f} s "
                    f"({where}); {moved:,} vertices moved by {mean_move:.3g} mean edge lengths "
                    f"on average, {max_move:.3g} at most")


def _enter_edit_mode(context, objects, active):
    """Put exactly ``objects`` (back) into Edit Mode with ``active`` active, keeping selection.

    ``object.mode_set(mode='EDIT')`` enters every selected mesh and ignores context overrides,
    and an object can be in Edit Mode without being selected, so the selection is set to
    ``objects`` for the call and restored right after.
    """
    view_layer = context.view_layer
    wanted = {ob.as_pointer() for ob in objects}
    changed = []
    for ob in view_layer.objects:
        want = ob.as_pointer() in wanted
        if ob.select_get() != want:
            changed.append(ob)
            ob.select_set(want)
    view_layer.objects.active = active
    bpy.ops.object.mode_set(mode='EDIT')
    for ob in changed:
        ob.select_set(not ob.select_get())
