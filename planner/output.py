"""Output files that never destroy what is at their path, for every command and figure.

A path is checked before any solving (:func:`check_output`, :func:`check_folder`), so
that a bad one is one error line with nothing half-done. Then :func:`write_text` and
:func:`write_figure` write it: a symlink is followed and its target replaced; a character
device or a FIFO is written through; a regular file (or a new path) is replaced
atomically, an existing file keeping its mode and a new one getting the umask's. Every
failure is one :class:`planner.errors.OutputError` and leaves the path as it was.
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from .compare import CaseReport, csv_text, figure_name, markdown_table
from .errors import OutputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Resolution of every figure written, in dots per inch.
FIGURE_DPI = 110
#: The figure formats written, by file suffix.
FIGURE_FORMATS = (".png", ".pdf", ".svg")


def _make_parent(path: Path) -> None:
    try:
        path.resolve().parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder of {str(path)!r}: {exc.strerror}") \
            from None


def check_output(path: str | Path) -> None:
    """Before solving: the folder of ``path`` exists (made if needed) and is writable, and
    ``path`` is not a directory."""
    path = Path(path)
    _make_parent(path)
    try:
        target = path.resolve() if path.is_symlink() else path
        if target.is_dir():
            raise OutputError(f"cannot write {str(path)!r}: it is a directory")
        if target.exists() and not target.is_file():
            return                                          # a device or a FIFO
        folder = target.resolve().parent
        if len(target.name.encode()) > os.pathconf(folder, "PC_NAME_MAX"):
            raise OutputError(f"cannot write {str(path)!r}: File name too long")
        # A file made and removed: permissions (which root's os.access ignores), read-only
        # and virtual file systems alike.
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".planner-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror}") from None


def check_folder(path: str | Path) -> None:
    """Before solving: ``path`` is a writable directory, or a new one that can be made."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot write into {str(path)!r}: it is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder {str(path)!r}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise OutputError(f"cannot write into {str(path)!r}: it is not writable")


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` by the rules in the module's docstring."""
    path = Path(path)
    _make_parent(path)
    try:
        target = path.resolve() if path.is_symlink() else path
        if target.exists() and not target.is_file():
            if target.is_dir():
                raise OutputError(f"cannot write {str(path)!r}: it is a directory")
            with open(target, "wb") as f:                  # a device or a FIFO
                f.write(data)
            return
        mode = target.stat().st_mode & 0o7777 if target.exists() else _default_mode()
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name[:32]}.",
                                   suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path``; ``-`` is standard output."""
    if str(path) == "-":
        write_stdout(text)
    else:
        write_bytes(path, text.encode())


def write_figure(fig: Figure, path: str | Path) -> None:
    """Render ``fig`` in the format of ``path``'s suffix (FIGURE_FORMATS), close it, and
    write it to ``path``. Matplotlib is imported where a figure is drawn, not with this
    module: pyplot is 0.7 s of the command line's 2.4 s start, which a plan without a
    figure does not need."""
    import matplotlib.pyplot as plt

    suffix = Path(path).suffix.lower()
    if suffix not in FIGURE_FORMATS:
        plt.close(fig)
        raise OutputError(f"cannot write {str(path)!r}: a figure is one of "
                          f"{', '.join(FIGURE_FORMATS)}")
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=suffix[1:], dpi=FIGURE_DPI)
    finally:
        plt.close(fig)
    write_bytes(path, buffer.getvalue())


def write_stdout(text: str) -> None:
    """``text`` to standard output. A failure (a full disk, a closed pipe) is one
    OutputError; what could not be written is dropped, so that the interpreter's exit
    does not fail again."""
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except OSError as exc:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
        raise OutputError(f"cannot write to stdout: {exc.strerror}") from None


def _default_mode() -> int:
    """The mode a new file gets from the umask (0666 & ~umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_comparison(reports: list[CaseReport], out_dir: str | Path,
                     figures: bool = True) -> None:
    """``compare.csv``, ``compare.md`` and (with ``figures``) one figure per case into
    ``out_dir``."""
    out = Path(out_dir)
    check_folder(out)
    if figures:
        from .plotting import plot_comparison

        for report in reports:
            write_figure(plot_comparison(report), out / figure_name(report))
    write_text(out / "compare.csv", csv_text(reports))
    write_text(out / "compare.md", markdown_table(reports))
