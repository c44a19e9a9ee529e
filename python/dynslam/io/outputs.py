"""Output files that never destroy anything: checked before the work, written whole or not at all.

:func:`check_outputs` runs before a command does its work and refuses an output that could not be
written (its folder is missing, it is a folder) or that would destroy an input (the same file,
also through a symbolic or hard link). :func:`replacing` and :func:`write_bytes` write to a
temporary file in the output's folder and rename it over the output once complete, so a full
disk or a crash leaves the previous file as it was; their errors name the output.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from dynslam.errors import DynslamError

__all__ = [
    "cannot_write",
    "check_outputs",
    "commit",
    "partial_path",
    "replacing",
    "write_bytes",
    "write_text",
]


def partial_path(path: str | Path) -> Path:
    """Where a new ``path`` is written before it is renamed: ``NAME.partial`` beside the file
    (beside the file a symbolic link at ``path`` points to, so that the link stays a link)."""
    final = _final(path)
    return final.with_name(final.name + ".partial")


def _final(path: str | Path) -> Path:
    """The file to replace: ``path``, or the file a symbolic link at ``path`` points to."""
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def commit(path: str | Path) -> None:
    """Rename the complete :func:`partial_path` of ``path`` over ``path``, with the old file's
    permissions; raises :class:`OSError`.

    The partial file is synced to the disk first, so that a crash cannot leave a renamed file
    whose data never reached the disk.
    """
    final = _final(path)
    partial = partial_path(path)
    with partial.open("rb+") as stream:
        os.fsync(stream.fileno())
    if final.exists():
        os.chmod(partial, stat.S_IMODE(final.stat().st_mode))
    os.replace(partial, final)


def cannot_write(path: str | Path, error: OSError) -> DynslamError:
    """The error for ``error`` while writing ``path``: ``poses.txt: cannot write: No space left
    on device`` (a failed write names no file of its own)."""
    return DynslamError(f"{path}: cannot write: {error.strerror or error}")


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path (:func:`partial_path`) to write ``path``'s new content to; it becomes
    ``path`` (:func:`commit`) when the block ends, and is removed when the block raises.

    An :class:`OSError` inside the block (it should only write the file) or while renaming
    raises :func:`cannot_write`'s error naming ``path``.
    """
    partial = partial_path(path)
    try:
        yield partial
        commit(path)
    except OSError as error:
        partial.unlink(missing_ok=True)
        raise cannot_write(path, error) from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through :func:`replacing`; returns ``path``."""
    with replacing(path) as partial:
        partial.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`replacing`; returns ``path``."""
    return write_bytes(path, text.encode("utf-8"))


def check_outputs(
    outputs: Iterable[str | Path | None],
    inputs: Iterable[str | Path | None] = (),
    *,
    make_folders: bool = False,
) -> None:
    """Raise :class:`DynslamError` naming the output when one of ``outputs`` (files; None entries
    are skipped) cannot be written or is one of ``inputs``:

    - it is an existing folder;
    - its folder does not exist (with ``make_folders``, the writer creates it: then the nearest
      existing folder above must be a folder);
    - its folder refuses a new file (read-only, no permission);
    - it is the same file as an input, by name or through a link;
    - two outputs are the same file.

    Meant to run before the work, so that a long run does not end in an error that was known at
    its start.
    """
    existing_inputs = [Path(p) for p in inputs if p is not None and Path(p).exists()]
    seen: dict[str, Path] = {}
    for output in outputs:
        if output is None:
            continue
        path = Path(output)
        if path.is_dir():
            raise DynslamError(f"{path}: is a folder, not a file to write")
        folder = path.parent
        if make_folders:
            while not folder.exists() and folder != folder.parent:
                folder = folder.parent
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "does not exist"
            raise DynslamError(f"{path}: cannot write: folder {folder} {what}")
        _probe(path, folder)
        if path.exists():
            for source in existing_inputs:
                if os.path.samefile(path, source):
                    raise DynslamError(
                        f"{path}: is the input {source}; refusing to overwrite an input"
                    )
        key = os.path.realpath(path)
        if key in seen:
            raise DynslamError(f"{path}: named twice as an output (also as {seen[key]})")
        seen[key] = path


def _probe(path: Path, folder: Path) -> None:
    """Raise naming ``path`` when ``folder`` does not take a new file (read-only file system,
    no permission); an anonymous temporary file leaves nothing behind."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise DynslamError(f"{path}: cannot write in {folder}: {error.strerror or error}") from None
