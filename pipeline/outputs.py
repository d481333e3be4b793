"""Output folders and files of the commands: checked up front, written only on success.

`check_output_folder` refuses an ``--out`` that exists and is not a folder (one clear line
instead of ``[Errno 17] File exists``); `output_folder` creates it and, when the command fails
before finishing, removes it again if it created it and nothing is left in it;
`replace_on_success` writes a file under a temporary name that becomes the real name only
when the writing block finishes, so a failure part-way leaves no partial file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def check_output_folder(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a Path; ValueError naming ``option`` when it exists and is not a folder."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{option} {p}: exists and is not a folder (expected an output folder)")
    return p


@contextmanager
def output_folder(path: str | Path, option: str = "--out") -> Iterator[Path]:
    """Create the output folder ``path`` (with parents) for the block; if the block raises and
    the folder did not exist before and is still empty, it is removed again."""
    p = check_output_folder(path, option)
    created = not p.exists()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"{option} {p}: cannot create the folder ({exc.strerror or exc})") from exc
    try:
        yield p
    except BaseException:
        if created and p.is_dir() and not any(p.iterdir()):
            p.rmdir()
        raise


@contextmanager
def replace_on_success(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; it is renamed to ``path`` when the
    block finishes and deleted when the block raises (``path`` is then left as it was)."""
    final = Path(path)
    tmp = final.with_name(f".{final.name}.partial")
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, final)
