"""The cornea's reference geometry, pure numpy: the biconic of clinical parameters, an elevation
map's fit, reference nodes from a file, and the structured grid whose lines follow the
collagen directions."""

from .biconic import Biconic, CorneaGeometry
from .elevation_map import TopographyParameters
from .grid import MeshParameters, StructuredGrid, build_grid, corner_scaled_jacobians, shape_factors
from .reference_nodes import reference_grid, reference_nodes
from .topography import ElevationFit, FittedSurface, fit_elevation_csv, fit_surface

__all__ = ["Biconic", "CorneaGeometry", "TopographyParameters", "MeshParameters", "StructuredGrid",
           "build_grid", "corner_scaled_jacobians", "shape_factors", "reference_grid", "reference_nodes",
           "ElevationFit", "FittedSurface", "fit_elevation_csv", "fit_surface"]
