"""Writing output files whole or not at all."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import CaseError

__all__ = ["check_out_dir", "replaced_dir", "write_csv", "write_text_atomic"]


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename.

    A reader never sees half a file, and a failed write leaves what was there.

    Raises
    ------
    CaseError
        When the folder does not exist or cannot be written, naming the path.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise CaseError.single(str(path), "", "no such folder to write into", str(folder))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=folder)
    except OSError as err:
        raise CaseError.single(str(path), "", f"cannot write: {err.strerror}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as open() would have made it, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def check_out_dir(out_dir: str | Path, ours: Collection[str]) -> Path:
    """The folder ``out_dir`` as an absolute path, if it can be written whole; checked before any
    work is done.

    A folder that exists may only hold files named in ``ours`` (what the command writes): it is
    replaced whole, and nothing else of the user's is removed.

    Raises
    ------
    CaseError
        Naming the path: empty, the root, a file, a folder holding other files, or a place that
        cannot be written.
    """
    if not str(out_dir).strip():
        raise CaseError.single("--out", "", "give the folder to write", str(out_dir))
    path = Path(out_dir).resolve()
    if path.parent == path:
        raise CaseError.single(str(out_dir), "", "cannot replace the root folder")
    if path.exists() and not path.is_dir():
        raise CaseError.single(str(out_dir), "", "is a file, not a folder to write into")
    if path.is_dir():
        others = sorted(p.name for p in path.iterdir() if p.name not in set(ours))
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            raise CaseError.single(
                str(out_dir),
                "",
                f"holds files this command does not write ({shown}): it would replace the "
                "folder whole, so give a new or empty folder",
            )
    base = path.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise CaseError.single(str(out_dir), "", "cannot write here", str(base))
    return path


@contextlib.contextmanager
def replaced_dir(out_dir: str | Path, ours: Collection[str]) -> Iterator[Path]:
    """A new folder beside ``out_dir`` to write into; on leaving without error it replaces
    ``out_dir`` whole, on an error it is removed and ``out_dir`` is left as it was.

    ``out_dir`` is checked first (:func:`check_out_dir`, with ``ours`` the names written).

    Raises
    ------
    CaseError
        When the folder cannot be written, naming the path.
    """
    out_dir = check_out_dir(out_dir, ours)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
    except OSError as err:
        raise CaseError.single(str(out_dir), "", f"cannot write: {err.strerror}") from None
    tmp.chmod(0o755)
    try:
        yield tmp
        old = None
        if out_dir.exists():
            old = out_dir.with_name(f".{out_dir.name}-old")
            if old.exists():
                shutil.rmtree(old)
            out_dir.rename(old)
        tmp.rename(out_dir)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_csv(df: pd.DataFrame, path: str | Path) -> None:
    """One convention in every CSV: no value is an empty cell, booleans are true/false."""
    out = df.copy()
    for col in out.columns:
        if out[col].dtype == bool:
            out[col] = out[col].map({True: "true", False: "false"})
        elif pd.api.types.is_float_dtype(out[col]):
            out[col] = out[col].where(np.isfinite(out[col]))
    out.to_csv(path, index=False, float_format="%.10g", na_rep="")
