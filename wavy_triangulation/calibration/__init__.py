"""Calibration of a flat-port refractive camera (Agrawal et al. 2012).

``axis``: the housing axis, target rotation and translation orthogonal to the
axis from the coplanarity constraint (§3, §6.1), with RANSAC; ``pose``: the
results and the decompositions of ``E``; ``five_point``: the essential-matrix
polynomial solver used by the 8-point method; ``axis_refine``: an optional
least-squares polish on the geometric coplanarity residual.
"""
from .axis import (AxisEstimate, PoseCandidate, axis_8_point, axis_11_point, axis_planar, coplanarity_residual,
                   decompose, ransac_axis)
from .errors import CalibrationError

__all__ = ['AxisEstimate', 'CalibrationError', 'PoseCandidate', 'axis_8_point', 'axis_11_point', 'axis_planar',
           'coplanarity_residual', 'decompose', 'ransac_axis']
