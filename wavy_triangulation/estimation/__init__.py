"""Stochastic triangulation (Alterman et al. 2017 §3-5, §7): likelihoods of a
track's 3D position from its distorted pixels, ML estimates and uncertainty boxes.
numpy only; never imports rclpy."""
from .continuous_ml import ContinuousConfig, estimate_tracks
from .covariance_fit import FitResult, fit_distortion
from .distortion_field import DistortionField, cross_view_correlation, fit_distortion_field
from .distortion_model import DistortionKind, DistortionModel, uncertainty_threshold
from .track_accumulator import AccumulatorConfig, TrackAccumulator, TrackBatch
from .track_estimate import EstimateStatus, TrackEstimate

__all__ = [
    'AccumulatorConfig', 'ContinuousConfig', 'DistortionField', 'DistortionKind', 'DistortionModel',
    'EstimateStatus', 'FitResult', 'TrackAccumulator', 'TrackBatch', 'TrackEstimate', 'cross_view_correlation',
    'estimate_tracks', 'fit_distortion', 'fit_distortion_field', 'uncertainty_threshold',
]
