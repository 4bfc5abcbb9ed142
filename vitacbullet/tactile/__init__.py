"""Optical tactile sensor simulation: a gel pad's depth imprint -> shaded image with moving markers.

``GelSensor`` (sensor.py) is the public entry point; ``ProbeRig`` (probe.py) presses indenters into a
single pad for tests, figures and analysis.
"""
from vitacbullet.tactile.config import PRESETS, SensorConfig
from vitacbullet.tactile.sensor import GelSensor

__all__ = ["GelSensor", "SensorConfig", "PRESETS", "ProbeRig"]


def __getattr__(name):
    if name == "ProbeRig":  # imported lazily: the rig creates its own pybullet client
        from vitacbullet.tactile.probe import ProbeRig
        return ProbeRig
    raise AttributeError(name)
