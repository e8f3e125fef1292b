"""The gcc layer of ILQG's compiled passes: flags, the on-disk library cache, messages.

:func:`compile_library` turns CasADi Functions (and the C loop of
:mod:`ocp.ilqg_native`) into one shared library, cached on disk under a hash of
the generated code, the flags and the CPU.  :func:`build_library` is the cache itself;
``solve_dms(compile=True)`` builds its NLP with it too.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile

import casadi as ca

from .ilqg_native import DRIVER_SOURCE

__all__ = ["FLAGS", "build_library", "compile_library", "default_cache_dir", "gcc_failure",
           "generated_code", "native_target"]

# gcc -O2 -march=native (FMA, AVX): on MACCEPA's backward pass 30 against 40 us per call for
# -O1 (-O1 -march=native 36, -O2 alone 36, -O3 no faster), for 2.7 against 1.5 s of gcc.
# The passes may reassociate and use reciprocals (the flags of -ffast-math that keep inf and
# NaN; not -ffast-math itself, whose link step would switch the process to flush-to-zero):
# solves 1.04-1.27x faster on the hitting tasks, costs within 6e-16, same iterations
# (benchmarks/results/ilqg.md).  The C loop opts out (ilqg_driver.c).
# -fno-semantic-interposition: CasADi's helpers (casadi_sq, casadi_copy) are global symbols,
# which -fPIC calls through the PLT, one call per square; without interposition gcc inlines
# them: solves 1.02-1.07x faster (medians per task, benchmarks/results/ilqg.md (g)), same
# iterations.
# Native code runs only on this CPU: the flags and gcc's resolved target are in the cache key.
FLAGS = ("-O2", "-march=native", "-fno-semantic-interposition", "-fassociative-math",
         "-fno-signed-zeros", "-fno-trapping-math", "-freciprocal-math", "-fno-math-errno")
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


def generated_code(fns: list, name: str) -> str:
    """The C code of ``fns`` (one CasADi code generator, no header), generated in a
    temporary folder, not the working one."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fn in fns:
            cg.add(fn)
        with open(cg.generate(tmp + os.sep)) as fh:
            return fh.read()


def build_library(code: str, cache_dir: str, name: str, flags=None) -> str:
    """Compile ``code`` into a shared library with gcc, cached on disk by a hash of the code,
    the flags and the CPU; returns its path.  ``flags`` default to :data:`FLAGS`."""
    flags = FLAGS if flags is None else tuple(flags)
    os.makedirs(cache_dir, exist_ok=True)
    key = "\n".join([*flags, native_target(), code])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    lib = os.path.join(cache_dir, f"{name}_{digest}.so")
    if not os.path.exists(lib):
        # unique source and library names (mkstemp): processes and threads building the same
        # key at once must not write into or delete each other's files; the rename is atomic
        fd, c_file = tempfile.mkstemp(prefix=f"{name}_{digest}.", suffix=".c", dir=cache_dir)
        tmp_lib = f"{c_file[:-2]}.so.tmp"
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(code)
            subprocess.run(["gcc", *flags, "-fPIC", "-shared", c_file, "-o", tmp_lib, "-lm"],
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
    return lib


def compile_library(fns: list, cache_dir: str) -> tuple[list, str]:
    """Compile ILQG's passes ``fns`` into one shared library (:func:`build_library`).

    ``fns``: ``ilqg_backward``, ``ilqg_forward`` (and the fused loop's line search), then
    ``ilqg_terminal`` and ``ilqg_backward_node``, which the library's own backward sweep
    calls in place (:func:`ocp.ilqg_build._backward_parts`).  One library: the line
    search's map over the rollout shares the rollout's code, so gcc compiles it once.
    The C loop and sweep (:mod:`ocp.ilqg_native`) are appended to it.
    Returns the external functions and the library's path.
    """
    code = generated_code(fns, "ilqg_passes") + "\n" + DRIVER_SOURCE
    lib = build_library(code, cache_dir, "ilqg_passes")
    return [ca.external(fn.name(), lib) for fn in fns], lib


def default_cache_dir() -> str:
    """Where compiled libraries go: ``$MFAL_CACHE`` or ``~/.cache/mfal/ilqg``.

    An empty (or blank) ``MFAL_CACHE``, as ``MFAL_CACHE= mfal solve wrist`` sets it,
    counts as unset: as a folder it would fail the build as gcc's fault."""
    value = os.environ.get("MFAL_CACHE", "")
    return value if value.strip() else os.path.join(os.path.expanduser("~"), ".cache",
                                                    "mfal", "ilqg")


def gcc_failure(error: Exception) -> str:
    """The error and the last lines of gcc's stderr (the cause), for messages."""
    stderr = getattr(error, "stderr", None) or b""
    text = stderr.decode(errors="replace") if isinstance(stderr, bytes) else str(stderr)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return f"{error}" + (f"; gcc: {' | '.join(lines[-5:])}" if lines else "")
