"""In-air intrinsics files -> :class:`~wavy_triangulation.geometry.LensModel`.

Calibration through a port starts from each camera's in-air calibration (Agrawal et al. 2012
§3: the intrinsics are known). Three file formats are read:

* ROS ``camera_calibration`` YAML (what ``camera_calibration`` / ``camera_info_manager``
  write): ``image_width``, ``image_height``, ``camera_matrix``, ``distortion_model``,
  ``distortion_coefficients`` (``{rows, cols, data}`` blocks);
* OpenCV ``FileStorage`` YAML/XML (``%YAML:1.0``), with ``camera_matrix`` /
  ``distortion_coefficients`` or the stereo sample's ``M1``/``D1`` (``--key 1`` or ``2``),
  image size from ``image_width``/``image_height`` when present;
* CamOdoCal ``KANNALA_BRANDT`` (``projection_parameters`` k2..k5, mu, mv, u0, v0): the
  polynomial ``theta_d = theta + k2 theta^3 + k3 theta^5 + k4 theta^7 + k5 theta^9`` is
  OpenCV's fisheye (ROS ``equidistant``) model with ``D = (k2, k3, k4, k5)``.

Every problem is one ``IntrinsicsError`` line naming the file and the field.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from .. import yaml_io
from ..errors import GeometryError, InputError
from ..geometry import LensModel


class IntrinsicsError(InputError):
    """An intrinsics file that cannot be read as a camera calibration."""


def read_intrinsics(path: str | Path, *, key: str = '', width: int | None = None,
                    height: int | None = None) -> LensModel:
    """The lens of an intrinsics file (module docstring for the formats).

    ``key``: suffix of OpenCV stereo entries (``'1'`` reads ``M1``/``D1``). ``width``/``height``
    supply the image size where the file has none (OpenCV stereo samples)."""
    p = Path(path)
    try:
        if p.stat().st_size > yaml_io.PARAMETER_LIMITS.max_bytes:  # before reading it whole
            raise IntrinsicsError(f'{p}: larger than {yaml_io.PARAMETER_LIMITS.max_bytes >> 20} MB: not an '
                                  'intrinsics file')
        text = p.read_text(encoding='utf-8', errors='replace')
    except OSError as exc:
        raise IntrinsicsError(f'{p}: cannot read intrinsics: {exc.strerror or exc}') from None
    if text.lstrip().startswith('%YAML:1.0') or p.suffix.lower() == '.xml':
        return _from_filestorage(p, key=key, width=width, height=height)
    try:
        doc = yaml_io.checked_load(text, str(p))  # no aliases: np.asarray would expand them
    except yaml_io.YamlRejected as exc:
        raise IntrinsicsError(str(exc)) from None
    except yaml.YAMLError as exc:
        raise IntrinsicsError(f'{p}: not YAML: {yaml_io.yaml_problem(exc)}') from None
    if not isinstance(doc, dict) or 'camera_matrix' not in doc:
        raise IntrinsicsError(f'{p}: no camera_matrix (expected a ROS camera_calibration YAML file)')
    k = _block(doc, 'camera_matrix', p, size=9).reshape(3, 3)
    d = _block(doc, 'distortion_coefficients', p) if 'distortion_coefficients' in doc else np.zeros(0)
    model = str(doc.get('distortion_model') or 'plumb_bob')
    w, h = doc.get('image_width', width), doc.get('image_height', height)
    return _lens(k, d, model, w, h, p)


def _block(doc: dict, name: str, path: Path, size: int | None = None) -> np.ndarray:
    block = doc.get(name)
    data = block.get('data') if isinstance(block, dict) else block
    try:
        arr = np.asarray(data, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise IntrinsicsError(f'{path}: {name} is not a list of numbers') from None
    if size is not None and arr.size != size:
        raise IntrinsicsError(f'{path}: {name} must hold {size} numbers, got {arr.size}')
    return arr


def _from_filestorage(path: Path, *, key: str, width: int | None, height: int | None) -> LensModel:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # OpenCV's parser: a malformed file raises, or returns NULL with one set
        cause = exc.__cause__ or exc.__context__ or exc
        reason = getattr(cause, 'err', None) or 'malformed'
        raise IntrinsicsError(f'{path}: not a readable OpenCV FileStorage file (OpenCV: {reason})') from None
    if not fs.isOpened():
        raise IntrinsicsError(f'{path}: OpenCV cannot open it as a FileStorage file')
    try:
        def real(name: str) -> float | None:
            node = fs.getNode(name)
            return None if node.empty() else float(node.real())

        w = real('image_width') or width
        h = real('image_height') or height
        if not fs.getNode('projection_parameters').empty():  # CamOdoCal
            model_type = fs.getNode('model_type').string()
            if model_type.upper() != 'KANNALA_BRANDT':
                raise IntrinsicsError(f'{path}: CamOdoCal model_type {model_type!r} is not supported '
                                      '(only KANNALA_BRANDT)')
            pp = fs.getNode('projection_parameters')
            vals = {n: pp.getNode(n) for n in ('k2', 'k3', 'k4', 'k5', 'mu', 'mv', 'u0', 'v0')}
            missing = [n for n, node in vals.items() if node.empty()]
            if missing:
                raise IntrinsicsError(f'{path}: projection_parameters lacks {", ".join(missing)}')
            v = {n: float(node.real()) for n, node in vals.items()}
            k = np.array([[v['mu'], 0.0, v['u0']], [0.0, v['mv'], v['v0']], [0.0, 0.0, 1.0]])
            return _lens(k, np.array([v['k2'], v['k3'], v['k4'], v['k5']]), 'equidistant', w, h, path)
        names = [('camera_matrix', 'distortion_coefficients'), (f'M{key}', f'D{key}'), ('K', 'D')]
        for kn, dn in names:
            if not fs.getNode(kn).empty():
                k = fs.getNode(kn).mat()
                d = fs.getNode(dn).mat() if not fs.getNode(dn).empty() else np.zeros(0)
                if k is None or np.asarray(k).size != 9:
                    raise IntrinsicsError(f'{path}: {kn} is not a 3x3 matrix')
                d = np.zeros(0) if d is None else np.asarray(d, dtype=np.float64).ravel()
                return _lens(np.asarray(k, dtype=np.float64), d, 'plumb_bob', w, h, path)
        raise IntrinsicsError(f'{path}: no camera_matrix, M{key} or projection_parameters entry')
    finally:
        fs.release()


def _lens(k: np.ndarray, d: np.ndarray, model: str, width: Any, height: Any, path: Path) -> LensModel:
    if width is None or height is None:
        raise IntrinsicsError(f'{path}: no image size (image_width/image_height); give width and height')
    if model == 'plumb_bob' and d.size > 5:
        model = 'rational_polynomial' if d.size == 8 else model
    try:
        return LensModel(k, d, model, int(width), int(height))
    except GeometryError as exc:  # LensModel's checks of the file's values
        raise IntrinsicsError(f'{path}: {exc}') from None
