"""Optical tactile sensor simulation: a gel pad's depth imprint -> shaded image with moving markers.

``GelSensor`` (sensor.py) is the public entry point. ``vitacbullet.sim.probe.ProbeRig`` presses
indenters into a single pad for tests, figures and analysis.
"""
from vitacbullet.tactile.config import SENSOR_KINDS, SENSOR_REVISION, SensorConfig
from vitacbullet.tactile.sensor import GelSensor

__all__ = ["GelSensor", "SensorConfig", "SENSOR_KINDS", "SENSOR_REVISION"]
