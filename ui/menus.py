"""Menu entries for DEC Smooth: Object > DEC Smooth and, in Edit Mode, Vertex > DEC Smooth."""

import bpy

from .panels import smooth_button


def draw_smooth_entry(self, context):
    self.layout.separator()
    smooth_button(self.layout, context, icon='MOD_SMOOTH')


# (menu, draw function): appended in register, removed in unregister.
_ENTRIES = (
    (bpy.types.VIEW3D_MT_object, draw_smooth_entry),
    (bpy.types.VIEW3D_MT_edit_mesh_vertices, draw_smooth_entry),
)


def register():
    for menu, draw in _ENTRIES:
        menu.append(draw)


def unregister():
    for menu, draw in _ENTRIES:
        menu.remove(draw)
