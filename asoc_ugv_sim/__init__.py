"""asoc_ugv_sim: the ASOC vehicle model, its simulation, and the simulator-side ROS tools.

The model is ROS-free (numpy in, numpy out); only the ``*_node`` modules import rclpy.
"""

from __future__ import annotations

from .model import AsocModel, ModelVariant, wrap_angle
from .params import ParameterError, VehicleParams, load_params_section, load_vehicle_params

__all__ = [
    "AsocModel",
    "ModelVariant",
    "ParameterError",
    "VehicleParams",
    "load_params_section",
    "load_vehicle_params",
    "wrap_angle",
]

__version__ = "0.1.0"
