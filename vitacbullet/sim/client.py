"""PyBullet client lifecycle: one DIRECT client per env, always closed, never a leaked server."""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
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


@contextmanager
def _stdout_silenced():
    """Point the process's stdout (fd 1) at /dev/null for a moment.

    Why: pybullet's C code prints a bare ``argv[0]=`` line on every connect, one per env, which buries
    the progress bars and tables of demos and evaluations. A missing or unusual fd 1 is left alone."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def connect(gui: bool = False) -> BulletClient:
    """A bare physics server (DIRECT unless ``gui``), without pybullet's stray ``argv[0]=`` line."""
    with _stdout_silenced():
        return BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


def make_client(physics_hz: float = 240.0, gui: bool = False) -> BulletClient:
    """A fresh physics server for an env. DIRECT by default: no display, TinyRenderer for cameras."""
    client = connect(gui)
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
