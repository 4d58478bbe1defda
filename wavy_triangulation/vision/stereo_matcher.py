"""Stereo track birth: the full matching pipeline of Alterman et al. 2017 §2.3 (Fig. 4).

    a. detect features in both images (optionally only inside caller masks, e.g. the
       regions not yet covered by live tracks),
    b. descriptor matches with Lowe's ratio test and the mutual check (``feature_matching``),
    c. the refractive epipolar gate: the pixels must be one airborne point given
       ``Sigma_x``, inside the height range of interest (``refractive_gate``),
    d. local geometric consistency, bounded distortion (``bounded_distortion``).

The result holds the surviving pixel pairs, their single-frame ML points and
``S`` values, and the count after every stage. Cameras of different focal lengths
(e.g. a right camera of half the resolution) are matched at a common scale: the
images are resampled to the longest focal length for detection only, and the
keypoints mapped back, since descriptors only match between alike scales.
Bad input never raises: an image that is not a non-empty 2-D uint8 array or of a
size other than its camera's, masks of the wrong shape, or images without features
(all black) give an empty result with zero counts from the failing stage on.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..geometry import RefractiveCamera
from .bounded_distortion import BoundedDistortionParams, bounded_distortion_filter
from .feature_matching import FeatureParams, Matches, detect, match_descriptors, valid_image
from .refractive_gate import GateParams, refractive_gate


@dataclass(frozen=True)
class StereoMatcherParams:
    """Settings of the whole pipeline (see the stage modules for each)."""

    features: FeatureParams = field(default_factory=FeatureParams)
    gate_quantile: float = 0.999
    min_height: float = 0.3
    max_height: float = 20.0
    gate_max_iterations: int = 6  # LM cap for matches the closed-form start does not pass: wrong ones,
    # mostly, and a birth can afford to lose the odd right one that needs more
    consistency: BoundedDistortionParams = field(default_factory=BoundedDistortionParams)

    def __post_init__(self) -> None:
        if not isinstance(self.features, FeatureParams):
            raise ValueError(f'StereoMatcherParams.features must be FeatureParams, got {type(self.features)}')
        if not isinstance(self.consistency, BoundedDistortionParams):
            raise ValueError('StereoMatcherParams.consistency must be BoundedDistortionParams, '
                             f'got {type(self.consistency)}')
        # the remaining fields are validated by GateParams when the matcher is built


@dataclass(frozen=True)
class StereoMatches:
    """Accepted correspondences: ``left``/``right`` pixels (M, 2), ML ``points`` (M, 3) in the
    rig frame, ``chi2`` (M,) = S at the ML point, and ``counts``: matches after each stage
    (``'left_features'``, ``'right_features'``, ``'raw'`` = left features with two candidates,
    ``'ratio_mutual'``, ``'gate'``, ``'consistency'``)."""

    left: np.ndarray
    right: np.ndarray
    points: np.ndarray
    chi2: np.ndarray
    counts: dict[str, int]

    @classmethod
    def empty(cls, counts: dict[str, int] | None = None) -> 'StereoMatches':
        base = dict.fromkeys(('left_features', 'right_features', 'raw', 'ratio_mutual', 'gate', 'consistency'), 0)
        base.update(counts or {})
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), base)

    def __len__(self) -> int:
        return len(self.chi2)


class StereoMatcher:
    """Births stereo correspondences for a two-camera rig (module docstring)."""

    def __init__(self, cameras: Sequence[RefractiveCamera], covariances: np.ndarray,
                 params: StereoMatcherParams = StereoMatcherParams()) -> None:
        """``cameras``: (left, right); ``covariances``: (2, 2, 2) ``Sigma_x`` per view (px^2).

        Raises ValueError (naming the field) for a bad configuration."""
        if len(cameras) != 2:
            raise ValueError(f'StereoMatcher.cameras must be (left, right), got {len(cameras)} cameras')
        self.cameras = tuple(cameras)
        self.params = params
        self.gate = GateParams(covariances=covariances, quantile=params.gate_quantile,
                               min_height=params.min_height, max_height=params.max_height,
                               max_iterations=params.gate_max_iterations)
        self.size = tuple((cam.lens.height, cam.lens.width) for cam in self.cameras)
        focal = np.array([np.sqrt(cam.lens.K[0, 0] * cam.lens.K[1, 1]) for cam in self.cameras])
        # detection scale per view: the same pixel size on the sky in both (1: as recorded)
        self._scale = tuple(float(s) if abs(s - 1.0) > 0.05 else 1.0 for s in focal.max() / focal)

    def _mask_ok(self, mask: np.ndarray | None, image: np.ndarray) -> bool:
        return mask is None or (isinstance(mask, np.ndarray) and mask.shape == image.shape)

    def match(self, left_img: np.ndarray, right_img: np.ndarray, left_mask: np.ndarray | None = None,
              right_mask: np.ndarray | None = None) -> StereoMatches:
        """Correspondences between a synchronised pair of (H, W) uint8 images.

        Masks (H, W) restrict detection to their non-zero pixels. Never raises on bad
        images or masks (module docstring): the result is then empty.
        """
        if not (valid_image(left_img) and valid_image(right_img)) \
                or left_img.shape != self.size[0] or right_img.shape != self.size[1] \
                or not (self._mask_ok(left_mask, left_img) and self._mask_ok(right_mask, right_img)):
            return StereoMatches.empty()
        fp = self.params.features
        pl, dl = self._detect(left_img, left_mask, self._scale[0])
        pr, dr = self._detect(right_img, right_mask, self._scale[1])
        counts = {'left_features': len(pl), 'right_features': len(pr), 'raw': len(pl) if len(pr) >= 2 else 0}
        matches = match_descriptors(pl, dl, pr, dr, fp)
        counts['ratio_mutual'] = len(matches)
        if not len(matches):
            return StereoMatches.empty(counts)
        gate = refractive_gate(self.cameras, np.stack([matches.left, matches.right], axis=1), self.gate)
        passed = matches.take(gate.accepted)
        points, chi2 = gate.points[gate.accepted], gate.chi2[gate.accepted]
        counts['gate'] = len(passed)
        # neighbours' disparities are compared at the common detection scale
        scale = np.array(self._scale)
        common = [px if s == 1.0 else (px + 0.5) * s - 0.5 for px, s in zip((passed.left, passed.right), scale)]
        keep = bounded_distortion_filter(*common, self.gate.covariances * (scale ** 2)[:, None, None],
                                         self.params.consistency)
        counts['consistency'] = int(keep.sum())
        return StereoMatches(passed.left[keep], passed.right[keep], points[keep], chi2[keep], counts)

    def _detect(self, image: np.ndarray, mask: np.ndarray | None, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """``detect`` on the image resampled by ``scale``, keypoints in the original pixels."""
        if scale == 1.0:
            return detect(image, self.params.features, mask)
        size = (int(round(image.shape[1] * scale)), int(round(image.shape[0] * scale)))
        big = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
        big_mask = None if mask is None else cv2.resize(np.asarray(mask, np.uint8), size,
                                                        interpolation=cv2.INTER_NEAREST)
        pts, desc = detect(big, self.params.features, big_mask)
        return (pts + 0.5) / scale - 0.5, desc  # pixel centres at integers in both grids

    def match_pairs(self, left_img: np.ndarray, right_img: np.ndarray) -> Matches:
        """Only stages a-b (no geometry), for diagnostics; empty on bad input."""
        if not (valid_image(left_img) and valid_image(right_img)):
            return Matches.empty()
        fp = self.params.features
        return match_descriptors(*detect(left_img, fp), *detect(right_img, fp), fp)
