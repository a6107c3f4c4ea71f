"""Operators (bpy.types.Operator subclasses) of DEC Polygon Tools; list each in ``classes``."""

import bpy

from . import advect, curvature, curve_smooth, hodge, laplacian_report, smooth

classes = (smooth.MESH_OT_dec_smooth, laplacian_report.MESH_OT_dec_laplacian_report,
           curvature.MESH_OT_dec_curvature, curve_smooth.CURVE_OT_dec_smooth,
           hodge.MESH_OT_dec_hodge_decompose, advect.MESH_OT_dec_advect)


def register():
    # Rebuilt now rather than at import, so the Laplacian menu lists dec.LAPLACIANS as it is.
    smooth.define_smoothing_properties(smooth.MESH_OT_dec_smooth)
    laplacian_report.MESH_OT_dec_laplacian_report.define_properties()
    curvature.MESH_OT_dec_curvature.define_properties()
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
