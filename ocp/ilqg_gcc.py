"""The gcc layer of ILQG's compiled passes: flags, the on-disk library cache, messages.

:func:`compile_library` turns CasADi Functions (and the C loop of
:mod:`ocp.ilqg_native`) into one shared library, cached on disk under a hash of
the generated code, the flags and the CPU.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile

import casadi as ca

from .ilqg_native import DRIVER_SOURCE

__all__ = ["FLAGS", "compile_library", "default_cache_dir", "gcc_failure", "native_target"]

# gcc -O2 -march=native (FMA, AVX): on MACCEPA's backward pass 30 against 40 us per call for
# -O1 (-O1 -march=native 36, -O2 alone 36, -O3 no faster), for 2.7 against 1.5 s of gcc.
# The passes may reassociate and use reciprocals (the flags of -ffast-math that keep inf and
# NaN; not -ffast-math itself, whose link step would switch the process to flush-to-zero):
# solves 1.07-1.25x faster on the hitting tasks, costs within 6e-16, same iterations
# (benchmarks/results/ilqg.md).  The C loop opts out (ilqg_driver.c).
# Native code runs only on this CPU: the flags and gcc's resolved target are in the cache key.
FLAGS = ("-O2", "-march=native", "-fassociative-math", "-fno-signed-zeros",
         "-fno-trapping-math", "-freciprocal-math", "-fno-math-errno")
TARGET: list = []  # gcc's resolved -march (once per process)
def native_target() -> str:
    """The CPU ``-march=native`` resolves to (e.g. "cooperlake"), for the cache key."""
    if not TARGET:
        out = subprocess.run(["gcc", "-march=native", "-Q", "--help=target"], check=True,
                             capture_output=True, text=True).stdout
        TARGET.append(next((line.split()[1] for line in out.splitlines()
                             if line.split()[:1] == ["-march="] and len(line.split()) > 1),
                            "unknown"))
    return TARGET[0]


def compile_library(fns: list, cache_dir: str) -> tuple[list, str]:
    """Compile ``fns`` into one shared library with gcc, cached on disk by a hash of the C code.

    One library: the line search's map over the rollout shares the rollout's code, so
    gcc compiles it once.  The C loop (:mod:`ocp.ilqg_native`) is appended to it.
    Returns the external functions and the library's path.
    """
    os.makedirs(cache_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("ilqg_passes.c", {"with_header": False})
        for fn in fns:
            cg.add(fn)
        with open(cg.generate(tmp + os.sep)) as fh:
            code = fh.read() + "\n" + DRIVER_SOURCE
    key = "\n".join([*FLAGS, native_target(), code])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    lib = os.path.join(cache_dir, f"ilqg_passes_{digest}.so")
    if not os.path.exists(lib):
        # unique source and library names (mkstemp): processes and threads building the same
        # key at once must not write into or delete each other's files; the rename is atomic
        fd, c_file = tempfile.mkstemp(prefix=f"ilqg_passes_{digest}.", suffix=".c",
                                      dir=cache_dir)
        tmp_lib = f"{c_file[:-2]}.so.tmp"
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(code)
            subprocess.run(["gcc", *FLAGS, "-fPIC", "-shared", c_file, "-o", tmp_lib, "-lm"],
                           check=True, capture_output=True)
            try:
                os.replace(tmp_lib, lib)
            except OSError:
                if not os.path.exists(lib):  # else another builder installed it
                    raise
        finally:
            for leftover in (c_file, tmp_lib):
                if os.path.exists(leftover):
                    os.remove(leftover)
    return [ca.external(fn.name(), lib) for fn in fns], lib


def default_cache_dir() -> str:
    """Where compiled libraries go: ``$MFAL_CACHE`` or ``~/.cache/mfal/ilqg``."""
    return os.environ.get("MFAL_CACHE", os.path.join(os.path.expanduser("~"), ".cache",
                                                     "mfal", "ilqg"))


def gcc_failure(error: Exception) -> str:
    """The error and the last lines of gcc's stderr (the cause), for messages."""
    stderr = getattr(error, "stderr", None) or b""
    text = stderr.decode(errors="replace") if isinstance(stderr, bytes) else str(stderr)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return f"{error}" + (f"; gcc: {' | '.join(lines[-5:])}" if lines else "")
