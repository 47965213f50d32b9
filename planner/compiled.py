"""CasADi functions compiled to C with the machine's compiler, cached on disk.

The library of a function is named by a hash of its generated C source, the compiler, its
flags and the CasADi version, so a terrain and chart planned again (in this process or
another) loads the library instead of compiling it. The cache is ``$PLANNER_CACHE_DIR``,
else ``$XDG_CACHE_HOME/planner/jit``, else ``~/.cache/planner/jit``; a library is written
under a temporary name and renamed, so concurrent processes never load a half-written one,
and beside it the SHA-256 of its bytes: a library that does not match (truncated or
damaged on disk, which would crash the process with SIGBUS when loaded) is built again.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

FLAGS = ("-O2", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """The compiler is missing or failed, or the cache is not writable."""


def cache_dir() -> Path:
    """Where compiled libraries are kept (see the module docstring)."""
    if os.environ.get("PLANNER_CACHE_DIR"):
        return Path(os.environ["PLANNER_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "planner" / "jit"


def compiled(function: ca.Function, compiler: str = "gcc") -> tuple[ca.Function, bool]:
    """``function`` (with its Jacobian, which CVODES asks for) as an external function
    loaded from a compiled library, and whether that library came from the cache.

    Raises CompileError when no library can be built; the caller falls back to CasADi's
    own evaluation.
    """
    name = function.name()
    with tempfile.TemporaryDirectory() as tmp:
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        generator.add(function.jacobian())
        source = Path(generator.generate(tmp + os.sep))
        key = hashlib.sha256(b"\0".join([
            source.read_bytes(), compiler.encode(), " ".join(FLAGS).encode(),
            ca.__version__.encode()])).hexdigest()[:24]
        library = cache_dir() / f"{name}_{key}.so"
        if _intact(library):
            try:
                return ca.external(name, str(library)), True
            except RuntimeError:        # a damaged library in the cache: build it again
                pass
        _build(source, library, compiler)
        try:
            return ca.external(name, str(library)), False
        except RuntimeError as exc:
            raise CompileError(f"cannot load {library}: {str(exc).splitlines()[-1]}") \
                from None


def _checksum_file(library: Path) -> Path:
    return library.with_name(f"{library.name}.sha256")


def _intact(library: Path) -> bool:
    """True when the library exists and its bytes match the checksum written with it."""
    try:
        recorded = _checksum_file(library).read_text().strip()
        return hashlib.sha256(library.read_bytes()).hexdigest() == recorded
    except OSError:
        return False


def _build(source: Path, library: Path, compiler: str) -> None:
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
        partial = library.with_name(f"{library.name}.{os.getpid()}.partial")
        run = subprocess.run([compiler, *FLAGS, str(source), "-o", str(partial)],
                             capture_output=True, text=True)
    except OSError as exc:
        raise CompileError(f"cannot compile with {compiler!r}: {exc}") from None
    if run.returncode != 0:
        partial.unlink(missing_ok=True)
        first = (run.stderr.strip().splitlines() or ["(no message)"])[0]
        raise CompileError(f"{compiler} failed: {first}")
    digest = hashlib.sha256(partial.read_bytes()).hexdigest()
    os.replace(partial, library)
    checksum = _checksum_file(library)
    written = checksum.with_name(f"{checksum.name}.{os.getpid()}.partial")
    written.write_text(digest + "\n")
    os.replace(written, checksum)
