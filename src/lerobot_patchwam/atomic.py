"""Write a folder so that it is either complete or absent: never half-written, never half-replaced."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_folder(target: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a path beside ``target``, not yet created, to write the new folder to; on success
    that folder replaces ``target``.

    An existing ``target`` is refused unless ``overwrite``, and then replaced only once the new
    content is complete. On any error (or an interrupt) the staging folder is removed and
    ``target`` is left as it was.
    """
    target = Path(target)
    if target.exists() and not overwrite:
        raise FileExistsError(
            f"{target} already exists. Choose another path, or pass overwrite=True (`--overwrite` on "
            "the command line) to replace it once the new one is complete."
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    try:
        content = staging / "content"
        yield content
        if target.exists():
            shutil.rmtree(target)
        content.rename(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
