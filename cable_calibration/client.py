"""The client helper's public import path: ``from cable_calibration.client import
GeometryClient, PublishedGeometry`` (:mod:`cable_calibration.ros.geometry_client`; needs rclpy).
Nothing in the package imports this module (``.importlinter`` states it), so the engine
imports without ROS."""

from .ros.geometry_client import GeometryClient, PublishedGeometry

__all__ = ["GeometryClient", "PublishedGeometry"]
