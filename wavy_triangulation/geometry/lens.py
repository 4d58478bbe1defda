"""Lens distortion of a ROS ``sensor_msgs/CameraInfo`` camera, both directions.

Conventions follow ROS / OpenCV. A point ``(X, Y, Z)`` in the camera optical
frame (z forward, x right, y down) has undistorted normalized coordinates
``m = (x, y) = (X/Z, Y/Z)``. It is distorted to ``(x_d, y_d)`` and mapped to
pixels by ``K``::

    u = fx * x_d + s * y_d + cx,    v = fy * y_d + cy        (s = K[0, 1], usually 0)

``plumb_bob`` (D = k1 k2 p1 p2 k3, fewer zero-padded) and ``rational_polynomial``
(D = k1 k2 p1 p2 k3 k4 k5 k6), Brown-Conrady with r^2 = x^2 + y^2::

    R   = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x_d = x R + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y R + p1 (r^2 + 2 y^2) + 2 p2 x y

``equidistant`` (D = k1 k2 k3 k4; OpenCV fisheye, Kannala-Brandt)::

    theta   = atan(r),  theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    (x_d, y_d) = (theta_d / r) (x, y)

Note that an equidistant lens with k = 0 is still a fisheye (r_d = theta), not
a pinhole. Points given as NaN come back NaN; pixels that cannot be undistorted
(outside the invertible part of the lens model) come back NaN too.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..errors import GeometryError, InputError
from .checks import ValueEquality, finite_array

MODELS: dict[str, tuple[int, ...]] = {
    'plumb_bob': (0, 1, 2, 3, 4, 5),
    'rational_polynomial': (0, 8),
    'equidistant': (4,),
}
_PADDED = {'plumb_bob': 5, 'rational_polynomial': 8, 'equidistant': 4}
_CV_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)  # 5-iteration default is ~0.05 px off
_NEWTON_STEPS = 2
_ROUND_TRIP_TOL_PX = 1e-6  # undistorted pixels whose re-projection misses by more are NaN


def _checked(values: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """``finite_array`` of a lens field, its refusal a GeometryError (a lens that cannot be built)."""
    try:
        return finite_array(values, name=name, shape=shape)
    except ValueError as exc:
        raise GeometryError(str(exc)) from None


def _validated(K: Any, D: Any, model: Any, width: Any, height: Any,
               names: tuple[str, str, str, str, str]) -> tuple[np.ndarray, np.ndarray, str, int, int]:
    """Check every field (GeometryError naming it); ``names`` label the fields in the messages."""
    nk, nd, nm, nw, nh = names
    if not isinstance(model, str) or model not in MODELS:
        raise GeometryError(f'{nm}: unknown distortion_model {model!r} (expected one of {sorted(MODELS)})')
    K = _checked(K, nk, (3, 3)).copy()
    for label, f in (('fx', K[0, 0]), ('fy', K[1, 1])):
        if not f > 0:
            raise GeometryError(f'{nk}: {label} must be > 0, got {float(f):g}')
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise GeometryError(f'{nk}: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}')
    if np.ndim(D) == 2 and 1 in np.shape(D):
        D = np.reshape(D, -1)  # OpenCV calibration returns (1, n)
    D = _checked(D, nd, (-1,))
    if D.size not in MODELS[model]:
        wanted = {'plumb_bob': 'at most 5', 'rational_polynomial': '8 (or 0)', 'equidistant': '4'}[model]
        raise GeometryError(f'{nd}: {model} takes {wanted} coefficients, got {D.size}')
    D = np.concatenate([D, np.zeros(_PADDED[model] - D.size)])
    for name, value in ((nw, width), (nh, height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            shown = value.item() if isinstance(value, np.generic) else value  # no np.int64(...) in messages
            raise GeometryError(f'{name}: must be a positive integer, got {shown!r}')
    K.flags.writeable = False
    D.flags.writeable = False
    return K, D, model, int(width), int(height)


def _camera_info_fields(info: Any) -> tuple[np.ndarray, np.ndarray, str, int, int]:
    """The validated ``K, D, model, width, height`` of a CameraInfo (InputError names the field)."""
    values = {}
    for field in ('k', 'd', 'distortion_model', 'width', 'height'):
        if not hasattr(info, field):
            raise InputError(f'CameraInfo.{field} missing (not a sensor_msgs/CameraInfo? got a '
                             f'{type(info).__name__})')
        values[field] = getattr(info, field)
    try:
        k, d = list(values['k']), list(values['d'])
    except TypeError as exc:
        raise InputError(f'CameraInfo.k and CameraInfo.d must be sequences: {exc}') from None
    k = _checked(k, 'CameraInfo.k', (9,)).reshape(3, 3)
    model = values['distortion_model']
    if model == '' and len(d) == 0:
        model = 'plumb_bob'
    return _validated(k, d, model, values['width'], values['height'],
                      ('CameraInfo.k', 'CameraInfo.d', 'CameraInfo.distortion_model',
                       'CameraInfo.width', 'CameraInfo.height'))


def _points(value: Any, *, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 2:
        raise ValueError(f'{name} must have shape (..., 2), got {arr.shape}')
    return arr


@dataclass(frozen=True, eq=False)
class LensModel(ValueEquality):
    """Intrinsics + distortion of one camera (see the module docstring for the equations).

    ``K`` (3, 3) float64; ``D`` (n,) float64 in ROS order, stored zero-padded to
    5 / 8 / 4 coefficients; ``model`` one of ``MODELS``; image ``width``, ``height``.
    Arrays are stored as read-only copies.
    """

    K: np.ndarray
    D: np.ndarray
    model: str
    width: int
    height: int

    def __post_init__(self) -> None:
        fields = _validated(self.K, self.D, self.model, self.width, self.height,
                            ('LensModel.K', 'LensModel.D', 'LensModel.model', 'LensModel.width',
                             'LensModel.height'))
        for key, value in zip(('K', 'D', 'model', 'width', 'height'), fields):
            object.__setattr__(self, key, value)

    @classmethod
    def from_camera_info(cls, info: Any) -> LensModel:
        """Build from a ``sensor_msgs/msg/CameraInfo`` (rclpy, rosbags or mcap_ros2; duck-typed).

        Uses ``k`` (9 values, row-major), ``d``, ``distortion_model``, ``width``,
        ``height``. An empty ``distortion_model`` with an empty ``d`` is a pinhole. A message
        that does not describe a camera is an :class:`~wavy_triangulation.errors.InputError`
        naming the field.
        """
        try:
            return cls(*_camera_info_fields(info))
        except GeometryError as exc:  # the field checks: here, a bad message
            raise InputError(str(exc)) from None

    @classmethod
    def pinhole(cls, *, fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> LensModel:
        """A distortion-free camera, ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        return cls(np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.zeros(0),
                   'plumb_bob', width, height)

    @property
    def has_distortion(self) -> bool:
        """False only for plumb_bob / rational_polynomial with all-zero coefficients."""
        return self.model == 'equidistant' or bool(np.any(self.D != 0.0))

    # -- forward: normalized -> pixel ------------------------------------------------------------
    def _distort(self, x: np.ndarray, y: np.ndarray, *, jacobian: bool) -> tuple[np.ndarray, ...]:
        """Distorted normalized ``(xd, yd)`` and, if asked, ``d(xd, yd)/d(x, y)`` entries."""
        if not self.has_distortion:
            one, zero = np.ones_like(x), np.zeros_like(x)
            return (x, y, one, zero, zero, one) if jacobian else (x, y)
        r2 = x * x + y * y
        if self.model == 'equidistant':
            k1, k2, k3, k4 = self.D
            r = np.sqrt(r2)
            th = np.arctan(r)
            t2 = th * th
            poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
            small = r < 1e-8  # atan(r)/r = 1 - r^2/3 + ... to machine precision
            safe_r = np.where(small, 1.0, r)
            s = poly * np.where(small, 1.0 - r2 / 3.0, th / safe_r)
            xd, yd = s * x, s * y
            if not jacobian:
                return xd, yd
            # d(theta_d)/dr = (1 + 3k1 t^2 + 5k2 t^4 + 7k3 t^6 + 9k4 t^8) / (1 + r^2); J = s I + g u u^T
            dpoly = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            g = np.where(small, 0.0, (dpoly / (1.0 + r2) - s) / np.where(small, 1.0, r2))
            return xd, yd, s + g * x * x, g * x * y, g * x * y, s + g * y * y
        k1, k2, p1, p2, k3 = self.D[:5]
        k4, k5, k6 = self.D[5:8] if self.model == 'rational_polynomial' else (0.0, 0.0, 0.0)
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        rad = num / den
        xy = x * y
        xd = x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
        if not jacobian:
            return xd, yd
        dnum = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3)
        dden = k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6)
        drad = 2.0 * (dnum * den - num * dden) / (den * den)  # d rad / d(r^2), times 2
        off = xy * drad + 2.0 * p1 * x + 2.0 * p2 * y
        return (xd, yd, rad + x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x, off, off,
                rad + y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x)

    def _to_pixel(self, xd: np.ndarray, yd: np.ndarray) -> np.ndarray:
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)

    def normalized_to_pixel(self, m: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of undistorted normalized coordinates ``m = (X/Z, Y/Z)`` (..., 2)."""
        m = _points(m, name='m')
        return self._to_pixel(*self._distort(m[..., 0], m[..., 1], jacobian=False))

    def normalized_to_pixel_jacobian(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) and the analytic ``d pixel / d m`` (..., 2, 2) at ``m`` (..., 2).

        ``J[..., i, j] = d pixel_i / d m_j``.
        """
        m = _points(m, name='m')
        xd, yd, a, b, c, d = self._distort(m[..., 0], m[..., 1], jacobian=True)
        K = self.K
        J = np.stack([np.stack([K[0, 0] * a + K[0, 1] * c, K[0, 0] * b + K[0, 1] * d], axis=-1),
                      np.stack([K[1, 1] * c, K[1, 1] * d], axis=-1)], axis=-2)
        return self._to_pixel(xd, yd), J

    # -- inverse: pixel -> normalized ------------------------------------------------------------
    def pixel_to_normalized(self, u: np.ndarray) -> np.ndarray:
        """Undistorted normalized coordinates (..., 2) of pixels ``u`` (..., 2).

        OpenCV (``cv2.undistortPoints`` / ``cv2.fisheye.undistortPoints``) gives the
        start, then Newton steps on ``distort(m) = K^-1 u`` with the analytic
        Jacobian polish it to ~1e-12 px. NaN where the input is NaN or where no
        solution re-projects within 1e-6 px (beyond the lens model's fold).
        """
        u = _points(u, name='u')
        K = self.K
        yd = (u[..., 1] - K[1, 2]) / K[1, 1]
        xd = (u[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if not self.has_distortion:
            return np.stack([xd, yd], axis=-1)
        target = np.stack([xd, yd], axis=-1).reshape(-1, 2)
        out = np.full_like(target, np.nan)
        ok = np.all(np.isfinite(target), axis=-1)
        if np.any(ok):
            src = np.ascontiguousarray(target[ok]).reshape(-1, 1, 2)
            if self.model == 'equidistant':
                m = cv2.fisheye.undistortPoints(src, np.eye(3), self.D, criteria=_CV_CRITERIA)
            else:
                m = cv2.undistortPoints(src, np.eye(3), self.D, criteria=_CV_CRITERIA)
            out[ok] = self._polish(m.reshape(-1, 2), target[ok])
        return out.reshape(u.shape)

    def _polish(self, m: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Newton steps solving distort(m) = target (N, 2); unconverged points become NaN."""
        with np.errstate(all='ignore'):
            for _ in range(_NEWTON_STEPS):
                xd, yd, a, b, c, d = self._distort(m[:, 0], m[:, 1], jacobian=True)
                ex, ey = xd - target[:, 0], yd - target[:, 1]
                det = a * d - b * c
                m = m - np.stack([d * ex - b * ey, a * ey - c * ex], axis=-1) / det[:, None]
            xd, yd, a, b, c, d = self._distort(m[:, 0], m[:, 1], jacobian=True)
            err = np.hypot(self.K[0, 0] * (xd - target[:, 0]), self.K[1, 1] * (yd - target[:, 1]))
            good = (err <= _ROUND_TRIP_TOL_PX) & (a * d - b * c > 0)  # > 0: not beyond the fold
        m[~good] = np.nan
        return m

    def pixel_to_ray(self, u: np.ndarray) -> np.ndarray:
        """Unit rays (..., 3) in the camera optical frame (z forward, x right, y down) of pixels (..., 2)."""
        m = self.pixel_to_normalized(u)
        ray = np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1)
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True)
