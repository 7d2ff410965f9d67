"""The physics core of tiremu: brush model, estimator, conditioning, input chain, filters.

Pure functions and small stateful objects on numpy arrays; no bus, socket or clock (the
one file it reads is a calibration file, in estimator.calibration). The package exports
the estimator itself; the other modules (axes, calibration, chain, contact, contact_load,
corrected, filters, noise, settling, residual) are imported by name, so importing the
estimator stays cheap (no scipy).
"""

from tiremu.estimator.brush import BrushForces, brush_forces, brush_theta, sliding_limit_angle
from tiremu.estimator.closed_form import adhesion_from_trail, cubic_residual, trail_from_adhesion
from tiremu.estimator.conditioning import SensorNoise, dmu_dx_over_mu, kappa_x
from tiremu.estimator.estimate import Estimate, EstimatorConfig, estimate
from tiremu.estimator.status import STATUS_WORDS, Status

__all__ = [
    "STATUS_WORDS",
    "BrushForces",
    "Estimate",
    "EstimatorConfig",
    "SensorNoise",
    "Status",
    "adhesion_from_trail",
    "brush_forces",
    "brush_theta",
    "cubic_residual",
    "dmu_dx_over_mu",
    "estimate",
    "kappa_x",
    "sliding_limit_angle",
    "trail_from_adhesion",
]
