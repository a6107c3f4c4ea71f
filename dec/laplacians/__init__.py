"""The registry of 0-form Laplacians: one place that names every discrete Laplacian the add-on offers.

    L, M = LAPLACIANS[name](mesh, **params)

L is the V x V sparse Laplacian with one sign convention for all entries, Delta ~ -nabla^2 (positive
semi-definite for the symmetric ones, L = M^-1 S with S the stiffness), M the sparse diagonal vertex
mass. Each entry also carries ``description`` (its trade-off, one line, shown in the UI),
``symmetric`` (M L is symmetric, so solvers may use it) and ``params`` (defaults).

Entries: pv, pv_stable, aw11, degoes20, bunge20, cotan, umbrella, scale_umbrella, mean_value.
``laplacian_report(mesh, name, **params)`` measures an entry's "No free lunch" properties (report.py).
"""
from .base import Laplacian, register, LAPLACIANS  # noqa: F401
from . import pv, pv_stable, aw11  # noqa: F401  (modules register their entries on import)
from . import degoes20, bunge20, cotan, umbrella, scale_umbrella, mean_value  # noqa: F401
from .report import format_report_rows, laplacian_report, spurious_null_mode

__all__ = ["LAPLACIANS", "Laplacian", "register", "laplacian_report", "format_report_rows",
           "spurious_null_mode"]
