"""Atomic file writes (a killed job leaves either the old file or the new one, never half of one),
output folders held by one process at a time, and the checks that refuse an input or output path before
any work starts."""
from __future__ import annotations

import contextlib
import functools
import inspect
import json
import os
import re
import tempfile
from pathlib import Path

import cv2
import numpy as np

from vitacbullet.errors import VitacError


def default_file_mode() -> int:
    """The mode ``open()`` gives a new file under this process's umask (mkstemp and safetensors give 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_bytes_atomic(path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_png_atomic(path, rgb) -> None:
    """Write an RGB uint8 image (H, W, 3) as a PNG, atomically."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb)[..., ::-1]))
    if not ok:
        raise ValueError(f"could not encode a PNG for {path}")
    write_bytes_atomic(path, buf.tobytes())


def write_json_atomic(path, obj) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def read_json(path, what: str = "file"):
    """Read JSON, turning a missing or corrupt file into a VitacError that names it."""
    path = Path(path)
    if not path.exists():
        raise VitacError(f"{what} {path} does not exist")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VitacError(f"{what} {path} is corrupt ({e}); delete it and recreate it") from None


def _check_creatable(path: Path, folder: Path, flag: str) -> None:
    """Refuse output ``path`` when its ``folder`` cannot be made: the nearest part of that folder that
    exists must be a writable folder. Nothing is created, so a refused command leaves nothing behind."""
    have = folder
    while not have.exists() and have != have.parent:
        have = have.parent
    if not have.is_dir():
        raise VitacError(f"{path} cannot be written: {have} is a file, not a folder; choose another {flag}")
    if not os.access(have, os.W_OK | os.X_OK):
        raise VitacError(f"{path} cannot be written: {have} is not writable for this user; choose "
                         f"another {flag} or fix its permissions")


def check_output_dir(path, what: str, flag: str = "--out") -> Path:
    """``path`` as an output folder of ``what``: refused (a VitacError) when it is a file or cannot be
    made, before any work starts."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise VitacError(f"{path} is a file, not a folder; {what} writes a folder there: choose another {flag}")
    _check_creatable(path, path, flag)
    return path


def check_output_file(path, what: str, suffix: str | None = None, flag: str = "--out") -> Path:
    """``path`` as an output file of ``what`` (ending in ``suffix`` when given): refused when it is a
    folder, has another suffix, or its folder cannot be made, before any work starts."""
    path = Path(path)
    if suffix is not None and path.suffix.lower() != suffix:
        raise VitacError(f"{path} must end in {suffix}; give a {suffix} file name")
    if path.is_dir():
        raise VitacError(f"{path} is a folder; {what} writes a file there: give a file name")
    _check_creatable(path, path.parent, flag)
    return path


def check_input(path, what: str, kind: str | None = None) -> Path:
    """``path`` as an existing input (``kind`` "file" or "folder" when only one will do)."""
    path = Path(path)
    if not path.exists():
        raise VitacError(f"{what} {path} does not exist; check the path")
    if kind == "file" and path.is_dir():
        raise VitacError(f"{what} {path} is a folder; give a file")
    if kind == "folder" and not path.is_dir():
        raise VitacError(f"{what} {path} is a file; give a folder")
    return path


@contextlib.contextmanager
def exclusive_dir(path, what: str):
    """Hold output folder ``path`` (made if missing) for this process while the block runs. A second
    process asking for the same folder gets a clear error instead of writing into it at the same time
    (two trainings of one benchmark cell would interleave their checkpoints). It is an flock on the
    folder itself: nothing is written into it, and the kernel drops the lock when the process dies, so
    a ``--resume`` after a kill never meets a stale lock. A folder the block leaves empty is removed
    again, so bad input leaves nothing behind. Where flock is missing (Windows), nothing is locked, nor
    by the ranks > 0 of a torchrun training, whose rank 0 holds the folder for all of them."""
    path = check_output_dir(path, what)
    made = not path.exists()
    path.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        fcntl = None
    fd = os.open(path, os.O_RDONLY) if fcntl and int(os.environ.get("RANK", "0")) == 0 else None
    try:
        if fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise VitacError(f"{path} is in use by another process, so {what} cannot write there now; wait "
                                 "for that process to finish or stop it, then rerun (with --resume to keep its "
                                 "work)") from None
        yield path
    finally:
        if fd is not None:
            os.close(fd)
        if made and path.is_dir() and not any(path.iterdir()):
            path.rmdir()


def holds_dir(arg: str, what: str):
    """Decorator: the call holds its output folder, the argument named ``arg`` (``exclusive_dir``)."""
    def wrap(fn):
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def call(*args, **kwargs):
            with exclusive_dir(sig.bind(*args, **kwargs).arguments[arg], what):
                return fn(*args, **kwargs)
        return call
    return wrap


def labeled_runs(items, flag: str = "--checkpoint") -> dict:
    """``LABEL=RUN`` strings (the diagnostics' ``--checkpoint``) to {label: run}, each run an existing folder."""
    runs = {}
    for item in items:
        label, sep, run = item.partition("=")
        if not sep or not label or not run:
            raise VitacError(f"{flag} {item!r}: write LABEL=RUN, e.g. ViTacMotor=runs/whiteboard_erasing/vitacmotor")
        if not Path(run).exists():
            raise VitacError(f"{flag} {item!r}: {run} does not exist; give a run or checkpoint folder")
        runs[label] = run
    return runs


def label_folder(label: str) -> str:
    """A folder name for a user's label: every character but letters, digits, _ and - becomes _."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", label)
