"""The node's ROS 2 parameters, declared from the settings table (descriptors with its ranges).

Every value is validated by :func:`~wavy_triangulation.settings.settings.settings_from_dotted`,
as a parameter file is by ``replay`` or ``run``: the same checks, the same one-line
:class:`~wavy_triangulation.errors.ParameterError` naming the parameter. A name given to the
node that is not a parameter (a typo in its parameter file) is such an error at start-up.

At start-up, integer values given for floating-point parameters (``density: 1000``) are accepted,
as the settings accept them. A live change (``ros2 param set``) passes rclpy's own checks first:
a value outside the descriptor's range, of another type (an integer for a double) or of an
undeclared name is refused by rclpy in its words; what passes them is validated by the settings
(rules between parameters too) and refused, or applied, with the table's wording. The
descriptors' ranges are closed (ROS has no open bound): an open bound of the table,
``distortion.alpha`` (0, 1], is in the description, and the settings refuse the bound itself.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..errors import ParameterError
from ..pipeline import PipelineParams
from ..settings.settings import Settings, describe, parameter_names, settings_from_dotted
from ..settings.table import Kind, Parameter as TableEntry

ROS_TYPES = {Kind.DOUBLE: Parameter.Type.DOUBLE, Kind.INTEGER: Parameter.Type.INTEGER, Kind.BOOL: Parameter.Type.BOOL,
             Kind.STRING: Parameter.Type.STRING, Kind.DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
             Kind.STRING_ARRAY: Parameter.Type.STRING_ARRAY}


def descriptor(name: str, entry: TableEntry) -> ParameterDescriptor:
    """The ROS descriptor of parameter ``name`` from its table ``entry`` (type, description, range)."""
    text = entry.description + (f' ({entry.unit})' if entry.unit else '') + \
        (f" (one of {', '.join(entry.choices)})" if entry.choices else '') + \
        (f' (range {entry.range_text()})' if entry.low_open else '')
    d = ParameterDescriptor(name=name, type=ROS_TYPES[entry.kind].value, description=text, read_only=entry.read_only)
    if entry.kind is Kind.DOUBLE and entry.low is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(entry.low), to_value=float(entry.high))]
    if entry.kind is Kind.INTEGER and entry.low is not None:
        d.integer_range = [IntegerRange(from_value=int(entry.low), to_value=int(entry.high), step=1)]
    return d


def declare_parameters(node: Node) -> Settings:
    """Validate the node's overrides (parameter files, ``-p``) and declare every parameter of the
    table on ``node`` with them; the validated settings. ParameterError for any bad or unknown name."""
    overrides: Mapping[str, Parameter] = getattr(node, '_parameter_overrides', {})
    given = settings_from_dotted({name: p.value for name, p in overrides.items()})
    cameras = list(given.values['cameras'])
    for name in parameter_names(cameras):
        entry = describe(name, cameras)
        assert entry is not None
        value = given.values.get(name)
        try:
            node.declare_parameter(name, ROS_TYPES[entry.kind] if value is None else value, descriptor(name, entry),
                                   ignore_override=True)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ParameterError(f'parameter {name}: {exc}') from None
    return read_settings(node)


def read_settings(node: Node, changed: Iterable[Parameter] = ()) -> Settings:
    """Validated settings of the node's current parameters, with ``changed`` applied on top."""
    dotted: dict[str, Any] = {name: p.value for name, p in node.get_parameters_by_prefix('').items()
                              if p.type_ != Parameter.Type.NOT_SET}
    dotted.update({p.name: p.value for p in changed})
    return settings_from_dotted(dotted)


def live_pipeline_params(settings: Settings) -> PipelineParams:
    """The node's pipeline: the settings' with births matched in the background, so no frame waits
    for the matcher."""
    p = settings.pipeline
    return dataclasses.replace(p, front_end=dataclasses.replace(p.front_end, async_births=True))
