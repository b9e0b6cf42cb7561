"""A declared parameter's rclpy descriptor (its description, read-only flag, range and choices;
the spec itself is data: `maisac_ros.graph.params.Param`)."""

from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from maisac_ros.graph.params import Param

__all__ = ['descriptor']


def descriptor(spec: Param) -> ParameterDescriptor:
    """What rclpy declares for ``spec``."""
    d = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.is_float:
        d.dynamic_typing = True  # accept `-p x:=1` / `[0, 1, 0]` (integers) for floats; coerced
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.lo is not None or spec.hi is not None:
        if isinstance(spec.default, bool):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [
                IntegerRange(
                    from_value=int(spec.lo if spec.lo is not None else -(2**63)),
                    to_value=int(spec.hi if spec.hi is not None else 2**63 - 1),
                    step=0,
                )
            ]
        else:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(spec.lo if spec.lo is not None else -math.inf),
                    to_value=float(spec.hi if spec.hi is not None else math.inf),
                    step=0.0,
                )
            ]
    return d
