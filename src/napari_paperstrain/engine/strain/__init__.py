"""Steps 6 and 7: millimetres, displacements, strains and Poisson's ratio.

:class:`StrainResult` holds mm positions, displacements (eq. 5), local strains over a
base of 2m pitches (eqs. 6-8) and the mean strains Sx, Sy; :func:`poisson_ratio` is eq. 9
and :func:`fit_poisson` its linear fit against strain (Fig. 6); :func:`jaw_slip` and
:func:`strain_profiles` (Fig. 5); :func:`local_curves` follows chosen nodes' local
strains for the force plots; :func:`static_noise` is the noise floor of frames at rest.
"""

from napari_paperstrain.engine.strain._load_axes import (
    ANGLE_WARNING_DEG,
    GridLoadAngle,
    grid_load_angle,
    load_axes_strains,
)
from napari_paperstrain.engine.strain._local import (
    COMPONENTS,
    DEFAULT_NODES,
    LocalCurve,
    NodeChoice,
    centre_node,
    local_curves,
    local_strain,
    max_strain_node,
    strain_fields,
)
from napari_paperstrain.engine.strain._noise import NoiseFloor, static_noise
from napari_paperstrain.engine.strain._poisson import (
    PoissonFit,
    fit_poisson,
    fit_warning,
    jaw_slip,
    mean_strain_noise,
    poisson_ratio,
    strain_profiles,
)
from napari_paperstrain.engine.strain._strain import (
    StrainResult,
    displacements,
    local_strains,
    mean_strains,
    scale_from_grid,
    strain_tensor,
    to_mm,
)

__all__ = [
    "ANGLE_WARNING_DEG",
    "COMPONENTS",
    "DEFAULT_NODES",
    "GridLoadAngle",
    "LocalCurve",
    "NodeChoice",
    "NoiseFloor",
    "PoissonFit",
    "StrainResult",
    "centre_node",
    "displacements",
    "fit_poisson",
    "fit_warning",
    "grid_load_angle",
    "jaw_slip",
    "load_axes_strains",
    "local_curves",
    "local_strain",
    "local_strains",
    "max_strain_node",
    "mean_strain_noise",
    "mean_strains",
    "poisson_ratio",
    "scale_from_grid",
    "static_noise",
    "strain_fields",
    "strain_profiles",
    "strain_tensor",
    "to_mm",
]
