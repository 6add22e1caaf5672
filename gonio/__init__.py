"""gonio: a virtual gonioreflectometer.

Bump-map heightfield -> periodic triangle microfacet mesh -> Embree ray
tracing from binned incident cells -> binned receiving hemisphere ->
tabulated BRDF in HDF5.
"""

from .errors import GonioError
from .heightfield import Heightfield
from .scene import Scene
from .simulate import simulate
from .table import BRDFTable

__all__ = ["BRDFTable", "GonioError", "Heightfield", "Scene", "simulate"]
