"""Write a folder so that it is either complete or absent: never half-written, never half-replaced."""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PARTIAL_MARKER = ".partial-"
OWNER_FILE = "owner.pid"


@contextmanager
def atomic_folder(target: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a path beside ``target``, not yet created, to write the new folder to; on success
    that folder replaces ``target``.

    An existing ``target`` is refused unless ``overwrite``, and then replaced only once the new
    content is complete: the old folder is first moved aside (into the staging folder), the new one
    renamed into place, and only then is the old one removed; if the swap is interrupted the old
    folder is moved back. On any error (or an interrupt) the staging folder is removed and
    ``target`` is left as it was.
    """
    target = Path(target)
    for stale in remove_stale_partials(target):
        logging.warning("Removed %s, left by an interrupted write of %s.", stale, target)
    if target.exists() and not overwrite:
        raise FileExistsError(
            f"{target} already exists. Choose another path, or pass overwrite=True (`--overwrite` on "
            "the command line) to replace it once the new one is complete."
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}{PARTIAL_MARKER}", dir=target.parent))
    (staging / OWNER_FILE).write_text(str(os.getpid()))
    content, old = staging / "content", staging / "old"
    try:
        yield content
        try:
            if target.exists():
                target.rename(old)
            content.rename(target)
        except BaseException:
            _restore(old, target)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _restore(old: Path, target: Path) -> None:
    if old.exists() and not target.exists():
        old.rename(target)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(target: str | Path) -> list[Path]:
    """Remove the staging folders that killed writes of ``target`` left beside it; returns them.

    A staging folder is stale when the process that made it is gone (a ``kill -9`` skips the
    cleanup above). If that write died in the middle of its swap, the old ``target`` it had moved
    aside is moved back first. Folders of a write still running are left alone.
    """
    target = Path(target)
    removed = []
    for staging in (
        sorted(target.parent.glob(f".{target.name}{PARTIAL_MARKER}*")) if target.parent.is_dir() else []
    ):
        owner = staging / OWNER_FILE
        try:
            pid = int(owner.read_text())
        except (OSError, ValueError):
            continue  # not one of ours, or still being created
        if _alive(pid):
            continue
        _restore(staging / "old", target)
        shutil.rmtree(staging, ignore_errors=True)
        removed.append(staging)
    return removed
