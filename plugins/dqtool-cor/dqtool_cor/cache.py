"""The on-disk cache of precomputed centres: content-addressed ``.npy`` files in a user cache folder.

A file's name is the SHA-256 of everything the centres depend on (rest positions, triangles, joints, weights, σ,
ε and the algorithm's version), so a changed weight or bind pose names another file: invalidation needs no
bookkeeping.  Files are written atomically (a temporary file in the same folder, then a rename) so a reader never
sees half a file, and a file that cannot be read as ``(N, 3)`` float64 is ignored (and rewritten).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

ALGORITHM = "dqtool-cor centres 1"
"""Part of every key: bump it when the precompute changes its results."""

_warned: set[str] = set()


def cache_folder() -> Path:
    """``$DQTOOL_CACHE_DIR/cor``, else ``$XDG_CACHE_HOME/dqtool/cor``, else ``~/.cache/dqtool/cor``."""
    base = os.environ.get("DQTOOL_CACHE_DIR")
    if base:
        return Path(base).expanduser() / "cor"
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return root / "dqtool" / "cor"


def content_key(positions, triangles, joints, weights, sigma: float, epsilon: float) -> str:
    """Hex SHA-256 of the inputs of the precompute (arrays hashed with their shapes, in fixed dtypes).

    Args:
        positions: the bind mesh ``(N, 3)``, or a list of arrays that identify it (see
            :func:`dqtool_cor.deform.bind_mesh`).
    """
    import hashlib  # the imports of the cache's work are here: loading the plugin does not pay for them

    digest = hashlib.sha256(ALGORITHM.encode())
    mesh = [positions] if isinstance(positions, np.ndarray) else list(positions)
    for name, array, dtype in (
        *((f"mesh {i}", part, np.asarray(part).dtype) for i, part in enumerate(mesh)),
        ("triangles", triangles, np.int64),
        ("joints", joints, np.int64),
        ("weights", weights, np.float64),
        ("parameters", [sigma, epsilon], np.float64),
    ):
        data = np.ascontiguousarray(array, dtype=dtype)
        digest.update(f"{name}:{data.shape}:".encode())
        digest.update(data.tobytes())
    return digest.hexdigest()


def cache_path(key: str) -> Path:
    return cache_folder() / f"{key}.npy"


def load(key: str, vertex_count: int) -> np.ndarray | None:
    """The cached ``(vertex_count, 3)`` float64 centres for ``key``, or None (absent, unreadable, wrong shape)."""
    path = cache_path(key)
    try:
        centres = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if centres.dtype != np.float64 or centres.shape != (vertex_count, 3):
        return None
    return centres


def save(key: str, centres: np.ndarray) -> Path | None:
    """Write the centres for ``key`` atomically; the path, or None (with one warning on stderr) if it failed."""
    folder = cache_folder()
    temporary = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        import tempfile

        handle, temporary = tempfile.mkstemp(prefix=f".{key[:16]}.", suffix=".tmp", dir=folder)
        with os.fdopen(handle, "wb") as out:
            np.save(out, np.ascontiguousarray(centres, dtype=np.float64), allow_pickle=False)
            out.flush()
            os.fsync(out.fileno())
        os.chmod(temporary, 0o644)  # mkstemp makes it private; a cache folder may be shared
        path = cache_path(key)
        os.replace(temporary, path)
        temporary = None
        return path
    except OSError as error:
        if str(folder) not in _warned:
            _warned.add(str(folder))
            print(
                f"dqtool-cor: warning: cannot cache centres of rotation in {folder}: {error.strerror or error}",
                file=sys.stderr,
            )
        return None
    finally:  # a failed write and an interruption (SIGINT, SIGTERM: dqtool.interrupts) leave no temporary file
        if temporary is not None:
            try:
                os.unlink(temporary)
            except OSError:
                pass
