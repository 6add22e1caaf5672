"""gonio: a virtual gonioreflectometer.

Bump-map heightfield -> periodic triangle microfacet mesh -> Embree ray
tracing from binned incident cells -> binned receiving hemisphere ->
tabulated BRDF in HDF5.
"""

from . import compare, fitting, foreign, models
from .errors import GonioError, GonioWarning
from .export import export
from .fitting import fit
from .heightfield import Heightfield, SeamWarning
from .run import simulate
from .scene import Scene
from .surface import analyse, measure_masking, measure_ndf, surface_stats
from .table import BRDFTable

__all__ = [
    "BRDFTable",
    "GonioError",
    "GonioWarning",
    "Heightfield",
    "Scene",
    "SeamWarning",
    "analyse",
    "compare",
    "export",
    "fit",
    "fitting",
    "foreign",
    "measure_masking",
    "measure_ndf",
    "models",
    "simulate",
    "surface_stats",
]
