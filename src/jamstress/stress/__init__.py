"""Stress of static packings: box stress, exact Hardy stress in Fourier space, pressure and
torque spectra (also by direction, in sectors), circle variances, exponents and theory checks (DESIGN.md §2.5–2.8).

Walled frames (``periodic=False``, experiments) are analysed on a region away from the walls
(``analysis_region``): windowed spectra on the region's grid and circles fully inside it.

Every function takes a packing duck-typed as ``box``, ``positions``, ``radii`` and ``contacts``
(``i``, ``j``, ``force`` on i from j), or a ``ContactGeometry`` made from one.
"""

from ._checks import (BalanceCheck, DecompositionCheck, ForceBalance, balance_residual, decomposition, force_balance,
                      decomposition_residual, particle_transform)
from ._fit import Exponent, FitResult, fit_eta, fit_exponent, fit_growth, fit_nu, jackknife
from ._directional import (Isotropy, SectorSpectrum, combine_sector_samples, fit_sector_exponents, sector_index,
                          sector_spectrum, spectrum_isotropy)
from ._fourier import (fourier_pressure, fourier_stress, fourier_stress_at, fourier_torque,
                       gauss_legendre_error_bound, node_count, nufft_plan_info, wavevectors)
from ..geometry import minimum_image
from ._circles import chord_fractions, circle_averages, disk_window
from ._geometry import ContactGeometry, box_stress, contact_geometry, net_forces, net_torques, pressure, wall_stress
from ._spectra import CrossSpectrum, Spectrum, cross_spectrum, density_fields, pressure_spectrum, torque_spectrum
from ._variance import Variance, combine_samples, pressure_variance, torque_variance
from ._walled import (DEFAULT_MARGIN_DIAMETERS, Region, analysis_region, split_segments, window_1d,
                      windowed_fields)
from . import synthetic

__all__ = [
    "BalanceCheck", "ContactGeometry", "ForceBalance", "force_balance", "DEFAULT_MARGIN_DIAMETERS", "Region", "analysis_region",
    "split_segments", "window_1d", "windowed_fields", "CrossSpectrum", "DecompositionCheck", "Exponent", "FitResult",
    "Isotropy", "Spectrum", "Variance", "combine_samples", "balance_residual", "box_stress", "chord_fractions",
    "wall_stress",
    "circle_averages", "contact_geometry", "cross_spectrum", "decomposition", "decomposition_residual",
    "density_fields", "disk_window", "fit_eta", "fit_exponent", "fit_growth", "fit_nu", "fit_sector_exponents",
    "jackknife", "SectorSpectrum", "combine_sector_samples", "sector_index", "sector_spectrum", "fourier_pressure",
    "fourier_stress",
    "fourier_stress_at", "fourier_torque", "gauss_legendre_error_bound", "minimum_image", "net_forces",
    "net_torques", "node_count", "nufft_plan_info", "particle_transform", "pressure", "pressure_spectrum",
    "pressure_variance", "spectrum_isotropy", "synthetic", "torque_spectrum", "torque_variance", "wavevectors",
]
