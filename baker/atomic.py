"""Outputs appear whole or not at all: written to a temporary file beside the target, then renamed.

A process killed while writing (SIGKILL, power loss) leaves its temporary file behind, named
`.<target name>.<random>.tmp<target suffix>`: hidden, never taken for the target, and found
again by `remove_stale_temporaries(target)`.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from pathlib import Path

from .errors import ExportError


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path with the target's suffix; rename it onto `path` on success.

    On any failure the temporary file is removed and the target is left as it was.
    """
    path = Path(path)
    if path.exists() and path.is_dir():
        raise ExportError(f"{path}: is a folder, not a file")
    if not path.parent.exists():
        raise ExportError(f"{path}: the folder {path.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_temporary_suffix(path), dir=path.parent)
    except OSError as exc:
        raise ExportError(f"{path}: cannot write here ({exc.strerror})") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        try:
            Path(tmp).write_bytes(data)
        except OSError as exc:
            raise ExportError(f"{path}: cannot write ({exc.strerror})") from None


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporary files that writes of `path` killed before their rename left
    behind; return them. Only call it where no other process is writing `path`."""
    path = Path(path)
    pattern = f"{glob.escape('.' + path.name)}.*{glob.escape(_temporary_suffix(path))}"
    removed = []
    for stale in map(Path, glob.glob(pattern, root_dir=path.parent)):
        stale = path.parent / stale
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()
            removed.append(stale)
    return removed


def _temporary_suffix(path: Path) -> str:
    return f".tmp{path.suffix}"
