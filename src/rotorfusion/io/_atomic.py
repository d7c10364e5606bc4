"""Atomic file output: write beside the target, then rename, so a failure leaves no partial file."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_output"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: str | os.PathLike[str], mode: str = "w", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file in ``path``'s folder; on success rename it to ``path``.

    The rename (:func:`os.replace`) is atomic on POSIX and Windows: readers see either the old
    file or the complete new one. If the block raises (including ``KeyboardInterrupt``) the
    temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or path-like
        The final file name.
    mode : {"w", "wb"}
        Text or binary mode.
    **open_kwargs
        Passed to :func:`open` (e.g. ``newline=""``, ``encoding="utf-8"``).

    Yields
    ------
    file object
        The open temporary file.

    Raises
    ------
    OSError
        When the folder does not exist or is not writable (nothing is created then).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    # the name is chosen before the file exists and the file is created inside the try, so a
    # signal (SIGTERM → an exception) arriving right after the creation still removes it; with
    # tempfile.mkstemp the file existed a few bytecodes before its name was known here
    name = str(target.parent / f".{target.name}.{os.urandom(6).hex()}.tmp")
    tmp: str | None = name
    try:
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o600)
        except FileExistsError:  # another writer's file by that name: not ours to remove
            tmp = None
            raise
        with os.fdopen(fd, mode, **open_kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file private (0600); give it the permissions open() would have.
        os.chmod(name, 0o666 & ~_umask())
        os.replace(name, target)
    except BaseException:
        if tmp is not None:
            with suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
