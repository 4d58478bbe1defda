"""Stochastic triangulation (Alterman et al. 2017 §3-5, §7): likelihoods of a
track's 3D position from its distorted pixels, ML estimates and uncertainty boxes.
numpy only; never imports rclpy."""
from .distortion_model import DistortionKind, DistortionModel, uncertainty_threshold
from .track_estimate import EstimateStatus, TrackEstimate

__all__ = ['DistortionKind', 'DistortionModel', 'EstimateStatus', 'TrackEstimate', 'uncertainty_threshold']
