"""Refractive camera geometry (numpy/OpenCV only, vectorised over points).

pixel <-> ray: lens (``lens``) -> flat port (``flat_port``) -> water ->
flat water-air interface (``flat_interface``) -> air, assembled in
``refractive_camera.RefractiveCamera``. Three forward projections through a
port: ``agrawal_afp`` (analytical), ``varifocal`` (fast), ``housing_newton``
(generic).
"""
from .flat_interface import FlatInterface
from .flat_port import FlatPortHousing
from .lens import LensModel
from .refractive_camera import AirRays, Projection, RefractiveCamera

__all__ = ['AirRays', 'FlatInterface', 'FlatPortHousing', 'LensModel', 'Projection', 'RefractiveCamera']
