"""Local features and descriptor matching for stereo track birth (Alterman et al. 2017 §2.3).

Detection is OpenCV SIFT [32], or binary AKAZE / ORB, on 8-bit grey images
(AKAZE only where the installed OpenCV has it: OpenCV 5 builds may not). Matching is brute
force on the full descriptor distance matrix (numpy, vectorised): Lowe's ratio
test (best distance < ``ratio`` x second best) and optionally the mutual
(cross) check, i.e. the left feature is also the best match of its right
partner. ``sift_ratio_matches`` is the plain SIFT + ratio baseline of the
paper's Fig. 4 [Top], with no other filtering.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_DETECTORS = ('sift', 'akaze', 'orb')


@dataclass(frozen=True)
class FeatureParams:
    """Detector and matcher settings.

    Attributes:
        detector: ``'sift'`` (float descriptors, L2), ``'akaze'`` or ``'orb'`` (binary, Hamming).
        max_features: at most this many keypoints per image (strongest response first).
        ratio: Lowe ratio threshold in (0, 1].
        mutual: also require the match to be the best in the right-to-left direction.
        min_contrast: drop keypoints whose centre is untextured: grey-level standard
            deviation over the 7x7 window at the keypoint below this (8-bit levels; 0 = off).
            Blobs centred on plain background (e.g. the corner of a target against the
            sky) have no surface point to triangulate or track.
        max_size_px: drop keypoints whose diameter (OpenCV ``size``) exceeds this (px): their
            centre is poorly defined under several-px distortions and large blobs often
            straddle occlusion boundaries.
    """

    detector: str = 'sift'
    max_features: int = 2000
    ratio: float = 0.8
    mutual: bool = True
    min_contrast: float = 4.0
    max_size_px: float = 32.0

    def __post_init__(self) -> None:
        if self.detector not in _DETECTORS:
            raise ValueError(f"FeatureParams.detector must be one of {_DETECTORS}, got {self.detector!r}")
        if self.detector == 'akaze' and not hasattr(cv2, 'AKAZE_create'):
            raise ValueError(f"FeatureParams.detector 'akaze' is not in this OpenCV build ({cv2.__version__}); "
                             "use 'sift' or 'orb'")
        if isinstance(self.max_features, bool) or not isinstance(self.max_features, (int, np.integer)) \
                or not 1 <= int(self.max_features) <= 50000:
            raise ValueError(f'FeatureParams.max_features must be an integer in [1, 50000], got {self.max_features!r}')
        if not isinstance(self.ratio, (int, float)) or not 0.0 < float(self.ratio) <= 1.0:
            raise ValueError(f'FeatureParams.ratio must be in (0, 1], got {self.ratio!r}')
        if not isinstance(self.mutual, (bool, np.bool_)):
            raise ValueError(f'FeatureParams.mutual must be a bool, got {self.mutual!r}')
        if not isinstance(self.min_contrast, (int, float)) or not 0.0 <= float(self.min_contrast) < 255.0:
            raise ValueError(f'FeatureParams.min_contrast must be in [0, 255), got {self.min_contrast!r}')
        if not isinstance(self.max_size_px, (int, float)) or not float(self.max_size_px) > 0.0:
            raise ValueError(f'FeatureParams.max_size_px must be > 0, got {self.max_size_px!r}')


@dataclass(frozen=True)
class Matches:
    """Putative correspondences: ``left`` and ``right`` pixels (M, 2) float64, descriptor
    ``distance`` (M,), and the keypoint indices ``left_index``/``right_index`` (M,) int."""

    left: np.ndarray
    right: np.ndarray
    distance: np.ndarray
    left_index: np.ndarray
    right_index: np.ndarray

    @classmethod
    def empty(cls) -> 'Matches':
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.intp),
                   np.zeros(0, dtype=np.intp))

    def __len__(self) -> int:
        return len(self.distance)

    def take(self, mask_or_index: np.ndarray) -> 'Matches':
        """The subset selected by a boolean mask (M,) or an index array."""
        s = np.asarray(mask_or_index)
        return Matches(self.left[s], self.right[s], self.distance[s], self.left_index[s], self.right_index[s])


def valid_image(image: object) -> bool:
    """True for a non-empty 2-D uint8 array (what :func:`detect` accepts)."""
    return isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 2 and min(image.shape) > 0


def _detector(params: FeatureParams) -> cv2.Feature2D:
    if params.detector == 'sift':
        return cv2.SIFT_create(nfeatures=int(params.max_features))
    if params.detector == 'orb':
        return cv2.ORB_create(nfeatures=int(params.max_features))
    return cv2.AKAZE_create()


def detect(image: np.ndarray, params: FeatureParams = FeatureParams(),
           mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints and descriptors of a grey image.

    Args:
        image: (H, W) uint8.
        params: detector settings.
        mask: optional (H, W) array; features are detected only where it is non-zero.

    Returns:
        ``points`` (N, 2) float64 pixel coordinates (x right, y down; pixel centres at
        integers) and ``descriptors`` (N, D): float32 for SIFT, uint8 (packed bits) for AKAZE / ORB.

    Raises:
        ValueError: image not a non-empty 2-D uint8 array, or mask of another shape.
    """
    if not valid_image(image):
        raise ValueError(f'detect: image must be a non-empty 2-D uint8 array, got '
                         f'{getattr(image, "dtype", type(image))} {getattr(image, "shape", "")}')
    cv_mask = None
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != image.shape:
            raise ValueError(f'detect: mask must have the image shape {image.shape}, got {m.shape}')
        cv_mask = (m != 0).astype(np.uint8) * 255
    width = {'sift': 128, 'akaze': 61, 'orb': 32}[params.detector]
    dtype = np.float32 if params.detector == 'sift' else np.uint8
    keypoints, desc = _detector(params).detectAndCompute(image, cv_mask)
    if not keypoints or desc is None:
        return np.zeros((0, 2)), np.zeros((0, width), dtype=dtype)
    points = np.array([k.pt for k in keypoints], dtype=np.float64)
    size = np.array([k.size for k in keypoints], dtype=np.float64)
    keep = size <= params.max_size_px
    if params.min_contrast > 0:
        keep &= _local_std(image, points) >= params.min_contrast
    keypoints = [k for k, ok in zip(keypoints, keep) if ok]
    points, desc = points[keep], desc[keep]
    if len(points) > params.max_features:  # AKAZE has no cap of its own; filtering above may not either
        order = np.argsort([-k.response for k in keypoints], kind='stable')[:params.max_features]
        points, desc = points[order], desc[order]
    return points, np.ascontiguousarray(desc)


def _local_std(image: np.ndarray, points: np.ndarray, window: int = 7) -> np.ndarray:
    """Grey-level standard deviation (N,) over the ``window`` x ``window`` box at each point."""
    x = image.astype(np.float32)
    mean = cv2.blur(x, (window, window))
    std = np.sqrt(np.maximum(cv2.blur(x * x, (window, window)) - mean * mean, 0.0))
    col = np.clip(np.rint(points[:, 0]).astype(np.intp), 0, image.shape[1] - 1)
    row = np.clip(np.rint(points[:, 1]).astype(np.intp), 0, image.shape[0] - 1)
    return std[row, col].astype(np.float64)


def _distance_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) L2 distances for float descriptors, Hamming distances for uint8 (packed bits)."""
    if a.dtype == np.uint8:
        # Hamming = popcount(a) + popcount(b) - 2 a.b on unpacked bits
        ba = np.unpackbits(a, axis=1).astype(np.float32)
        bb = np.unpackbits(b, axis=1).astype(np.float32)
        return ba.sum(1)[:, None] + bb.sum(1)[None, :] - 2.0 * (ba @ bb.T)
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    d2 = (fa * fa).sum(1)[:, None] + (fb * fb).sum(1)[None, :] - 2.0 * (fa @ fb.T)
    return np.sqrt(np.maximum(d2, 0.0))


def match_descriptors(left_points: np.ndarray, left_desc: np.ndarray, right_points: np.ndarray,
                      right_desc: np.ndarray, params: FeatureParams = FeatureParams()) -> Matches:
    """Nearest-neighbour matches left -> right with the ratio test and optional mutual check.

    Args:
        left_points: (N, 2), left_desc: (N, D); right_points: (K, 2), right_desc: (K, D)
        (as returned by :func:`detect`; both sides of one descriptor type).
        params: ``ratio`` and ``mutual``.

    Returns:
        :class:`Matches`, ordered by left keypoint index, one per distinct pixel pair (the
        closest). With fewer than two right candidates the ratio test cannot pass: no matches.
    """
    n, k = len(left_desc), len(right_desc)
    if n == 0 or k < 2 or left_desc.dtype != right_desc.dtype or left_desc.shape[1:] != right_desc.shape[1:]:
        return Matches.empty()
    rows = np.arange(n)
    if left_desc.dtype == np.uint8:
        # binary descriptors: OpenCV's popcount nearest neighbours, 1.7x faster than the full
        # (N, K) matrix in numpy; ties go to the lowest index either way
        d_two, two = cv2.batchDistance(left_desc, right_desc, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=2)
        d1, d2, best = d_two[:, 0].astype(np.float64), d_two[:, 1].astype(np.float64), two[:, 0].astype(np.intp)
        keep = (d1 < params.ratio * d2) & (best >= 0)
        if params.mutual:
            _, back = cv2.batchDistance(right_desc, left_desc, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=1)
            keep &= back[np.clip(best, 0, k - 1), 0] == rows
    else:
        dist = _distance_matrix(left_desc, right_desc)
        two = np.argpartition(dist, 1, axis=1)[:, :2]
        d_two = dist[rows[:, None], two]
        first = np.argmin(d_two, axis=1)
        best = two[rows, first]
        d1, d2 = d_two[rows, first], d_two[rows, 1 - first]
        keep = d1 < params.ratio * d2
        if params.mutual:
            keep &= np.argmin(dist, axis=0)[best] == rows
    idx = rows[keep]
    lp, rp = np.asarray(left_points, dtype=np.float64), np.asarray(right_points, dtype=np.float64)
    # SIFT repeats a keypoint per dominant orientation: one match per pixel pair
    pair = np.round(np.concatenate([lp[idx], rp[best[idx]]], axis=1), 3)
    order = np.lexsort((d1[idx],) + tuple(pair.T[::-1]))
    first_of = np.ones(len(order), dtype=bool)
    first_of[1:] = (np.diff(pair[order], axis=0) != 0).any(axis=1)
    idx = np.sort(idx[order[first_of]])
    return Matches(lp[idx], rp[best[idx]],
                   d1[idx].astype(np.float64), idx.astype(np.intp), best[idx].astype(np.intp))


def sift_ratio_matches(left_img: np.ndarray, right_img: np.ndarray, ratio: float = 0.8,
                       max_features: int = 2000) -> Matches:
    """The Fig. 4 [Top] baseline: SIFT keypoints matched with the ratio test only (no mutual
    check, no geometry). Invalid images (see :func:`valid_image`) give no matches."""
    if not (valid_image(left_img) and valid_image(right_img)):
        return Matches.empty()
    params = FeatureParams(detector='sift', max_features=max_features, ratio=ratio, mutual=False, min_contrast=0.0,
                           max_size_px=float('inf'))
    pl, dl = detect(left_img, params)
    pr, dr = detect(right_img, params)
    return match_descriptors(pl, dl, pr, dr, params)
