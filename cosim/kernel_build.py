"""Build and find the C step kernel (``cosim/kernel/step_kernel.c``) as a small shared library.

``pip install .`` builds it into the package (``cosim/_built/``, see setup.py) with the same
warnings-as-errors flags; an editable install or a source checkout builds it on first use into a
per-user cache keyed by a fingerprint of its sources and of fmpy's FMI headers
(``$FLEXLINK_CACHE_DIR/kernel/<fingerprint>/`` or ``~/.cache/flexlink-cosim/kernel/...``), under a
file lock so that parallel processes build it once. It needs a C compiler (``cc``, or ``$CC``);
without one `kernel_library` raises `KernelUnavailable` and the master runs its Python path.
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from cosim.errors import CosimError

logger = logging.getLogger(__name__)

SOURCE_DIR = Path(__file__).resolve().parent / "kernel"
SOURCES = ("step_kernel.c", "step_kernel.h")
BUILT_DIR = Path(__file__).resolve().parent / "_built"
LIBRARY = "libflxkernel.so"
FINGERPRINT_FILE = "KERNEL_FINGERPRINT"
#: Warnings are errors, as for the FMUs.
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-Wall", "-Wextra", "-Wconversion", "-Werror",
          "-fvisibility=default")


class KernelUnavailable(CosimError, RuntimeError):
    """The C step kernel cannot be built or loaded (no compiler, compile error)."""


#: Environment variable that chooses the engine of ``Master(kernel=None)``: ``auto`` (the kernel
#: when it builds, else the Python path with a warning), ``on`` (the kernel or an error) or ``off``.
KERNEL_ENV = "FLEXLINK_KERNEL"
_KERNEL_CHOICES = {"auto": None, "on": True, "off": False}


def kernel_setting(kernel: bool | None) -> bool | None:
    """The engine setting of a master: ``kernel`` itself when True/False, else ``$FLEXLINK_KERNEL``.

    Parameters
    ----------
    kernel : bool or None
        ``Master(kernel=...)``.

    Returns
    -------
    bool or None
        True (kernel required), False (Python path), None (kernel when it can be built).

    Raises
    ------
    CosimError
        ``$FLEXLINK_KERNEL`` is set to something else than auto, on or off.
    """
    if kernel is not None:
        return bool(kernel)
    raw = os.environ.get(KERNEL_ENV, "auto")
    try:
        return _KERNEL_CHOICES[raw.strip().lower()]
    except KeyError:
        raise CosimError(f"{KERNEL_ENV}={raw!r} is not a kernel setting: use auto (the default), on or off") from None


def _headers() -> Path:
    import fmpy  # noqa: PLC0415

    return Path(fmpy.__file__).resolve().parent / "c-code"


def fingerprint(source_dir: Path = SOURCE_DIR) -> str:
    """SHA-256 over the kernel's sources, fmpy's FMI headers and the flags."""
    digest = hashlib.sha256(" ".join(CFLAGS).encode())
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (source_dir / name).read_bytes())
    for header in sorted(_headers().glob("fmi[23]*.h")):
        digest.update(header.name.encode() + b"\0" + header.read_bytes())
    return digest.hexdigest()


def compile_kernel(out_dir: Path, source_dir: Path = SOURCE_DIR) -> Path:
    """Compile the kernel into ``out_dir/libflxkernel.so`` (atomically) and return its path.

    Raises
    ------
    KernelUnavailable
        No C compiler, or the compiler failed (its output is in the message).
    """
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise KernelUnavailable("no C compiler (cc) found to build the step kernel; install gcc, or run the "
                                "master with kernel=False")
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / LIBRARY
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{LIBRARY}.", suffix=".tmp")
    os.close(fd)
    cmd = [compiler, *CFLAGS, f"-I{_headers()}", f"-I{source_dir}", str(source_dir / "step_kernel.c"), "-o", tmp,
           "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            raise KernelUnavailable(f"compiling the step kernel failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    (out_dir / FINGERPRINT_FILE).write_text(fingerprint(source_dir) + "\n")
    logger.info("built the step kernel %s", target)
    return target


def _cache_root() -> Path:
    base = os.environ.get("FLEXLINK_CACHE_DIR")
    if base:
        return Path(base) / "kernel"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "flexlink-cosim" / "kernel"


def kernel_library() -> Path:
    """Path of a kernel library built from the current sources (building it when needed)."""
    wanted = fingerprint()
    built = BUILT_DIR / LIBRARY
    stamp = BUILT_DIR / FINGERPRINT_FILE
    if built.is_file() and stamp.is_file() and stamp.read_text().strip() == wanted:
        return built
    folder = _cache_root() / wanted[:16]
    library = folder / LIBRARY
    if library.is_file():
        return library
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not library.is_file():
            compile_kernel(folder)
    return library


__all__ = ["KernelUnavailable", "compile_kernel", "fingerprint", "kernel_library"]
