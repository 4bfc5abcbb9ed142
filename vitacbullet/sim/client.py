"""PyBullet client lifecycle: one DIRECT client per env, always closed, never a leaked server."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import pybullet
from pybullet_utils.bullet_client import BulletClient


def urdf_path(name: str) -> str:
    """Absolute path of a URDF shipped in the package's urdf/ folder."""
    path = Path(str(resources.files("vitacbullet.urdf"))) / name
    if not path.exists():
        raise FileNotFoundError(f"URDF {name!r} is not in {path.parent}")
    return str(path)


def make_client(physics_hz: float = 240.0, gui: bool = False) -> BulletClient:
    """A fresh physics server. DIRECT by default: no display, TinyRenderer for cameras."""
    client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    client.setTimeStep(1.0 / physics_hz)
    client.setGravity(0, 0, -9.81)
    # deterministic solver settings: a fixed iteration count, no sleeping
    client.setPhysicsEngineParameter(numSolverIterations=50, deterministicOverlappingPairs=1)
    return client


def close_client(client: BulletClient | None) -> None:
    """Disconnect, tolerating an already-closed client (close() may run twice)."""
    if client is None:
        return
    try:
        client.disconnect()
    except pybullet.error:
        pass
