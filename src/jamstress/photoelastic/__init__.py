"""Photoelastic images of disk packings: forward model, G², force inversion, detection.

``render`` / ``stress_difference`` draw what a packing looks like between crossed circular
polarisers; ``gradient_squared`` and ``disk_g2`` give the classic G² force estimate; ``solve``
fits every disk's contact forces to an image; ``detect_disks`` / ``detect_contacts`` read real
photographs. Conventions: docs/photoelastic.md and ``jamstress.photoelastic.forward``.
"""

from .forward import Loads, apply_psf, image_shape, pixel_owners, render, rim_loads, stress_difference
from .detect import Detection, detect_disks, detect_packing
from .images import read_image, write_image
from .inversion import Solution, solve
from .gsquared import G2Calibration, calibrate_g2, disk_g2, gradient_squared

__all__ = ["Detection", "detect_disks", "detect_packing", "read_image", "write_image", "Solution", "solve", "G2Calibration", "calibrate_g2", "disk_g2", "gradient_squared", "Loads", "apply_psf", "image_shape", "pixel_owners", "render", "rim_loads", "stress_difference"]
