"""The native front library that every FMU ships as ``binaries/linux64/<Model>.so``.

``build/native/fmi2_front.c`` (C99, one file, with its own ``fmi2_types.h``) loads
libpython when the host is not Python and is the whole bridge between the host and the
pythonfmu facade (the CPython C API, looked up with dlsym): it is the only native library
an FMU ships. It is compiled with ``zig cc`` (the ``ziglang`` package) for
``x86_64-linux-gnu.2.17``, so it needs no glibc symbol newer than 2.17 (manylinux2014);
``TAKEOVER_CC=gcc`` builds it with the system's gcc instead, and then needs the build
machine's glibc. See ``docs/native_hosts.md``.

    compile_front(out_dir)      -> the compiled front (cached by a hash of its sources)
    compile_stepper(out_dir)    -> the master's native tick (takeover/engine/stepper.c)
    fmu_files(model_id)         -> archive name -> file path or bytes, for build_one
    source_digest()             -> what goes into an FMU's content hash
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
NATIVE = HERE / "native"
SOURCES = (NATIVE / "fmi2_front.c", NATIVE / "fmi2_types.h")
#: where the compiled front is cached (build/out is never committed)
DEFAULT_OUT = HERE / "out" / "native"
#: the oldest glibc the front needs (the target zig cc compiles for)
GLIBC_TARGET = "2.17"
#: the Python packages the FMUs import; the front checks them when it starts Python itself
REQUIRED_MODULES = ("numpy", "scipy", "attrs")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wno-format-truncation", "-fPIC", "-shared",
          "-fvisibility=hidden"]
LIBS = ["-ldl", "-lpthread"]


def compiler() -> list[str]:
    """The C compiler command: zig cc for glibc 2.17 (the default), or ``TAKEOVER_CC``
    (e.g. ``gcc``: the FMUs then need the build machine's glibc)."""
    cc = os.environ.get("TAKEOVER_CC")
    if cc:
        if shutil.which(cc) is None:
            raise SystemExit(f"build/native.py: TAKEOVER_CC={cc!r} was not found")
        return [cc]
    try:
        import ziglang  # noqa: F401  (a dependency in pyproject.toml)
    except ImportError:
        raise SystemExit("build/native.py: the ziglang package is missing (pip install ziglang, or "
                         "`make fmus`, which installs the project's dependencies); TAKEOVER_CC=gcc "
                         "builds with gcc instead, for this machine's glibc only") from None
    return [sys.executable, "-m", "ziglang", "cc", "-target", f"x86_64-linux-gnu.{GLIBC_TARGET}"]


def source_digest() -> str:
    """A hash of the front's sources, compiler and flags (its cache key)."""
    h = hashlib.sha256()
    for src in SOURCES:
        h.update(src.name.encode())
        h.update(src.read_bytes())
    h.update(" ".join(CFLAGS + LIBS + [os.environ.get("TAKEOVER_CC") or f"zig-{GLIBC_TARGET}"]).encode())
    return h.hexdigest()


def _compile(name: str, source: Path, digest: str, out_dir: Path, libs: list[str]) -> Path:
    """Compile ``source`` into ``out_dir/<name>-<digest>.so`` once (the cached file when it
    exists); older builds of it are removed."""
    out_dir = Path(out_dir)
    target = out_dir / f"{name}-{digest}.so"
    if target.exists():
        return target
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    cmd = [*compiler(), *CFLAGS, "-I", str(source.parent), "-o", tmp, str(source), *libs]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        os.unlink(tmp)
        raise SystemExit(f"compiling {source.name} failed:\n{' '.join(cmd)}\n{result.stderr}")
    os.replace(tmp, target)
    for stale in out_dir.glob(f"{name}-*.so"):  # builds of older sources
        if stale != target:
            stale.unlink(missing_ok=True)
    return target


def compile_front(out_dir: Path | str = DEFAULT_OUT) -> Path:
    """Compile the front library once per source hash; returns the cached ``.so``."""
    return _compile("fmi2_front", SOURCES[0], source_digest()[:16], out_dir, LIBS)


def compile_stepper(out_dir: Path | str = DEFAULT_OUT) -> Path:
    """Compile the master's native tick (``takeover/engine/stepper.c``, see
    ``takeover/engine/stepper.py``) under the name the master looks for."""
    if str(HERE.parent) not in sys.path:  # the repository's takeover package
        sys.path.insert(0, str(HERE.parent))
    from takeover.engine import stepper
    return _compile("stepper", stepper.SOURCE, stepper.digest(), out_dir, [])


def compile_kernel(out_dir: Path | str = DEFAULT_OUT) -> Path:
    """Compile the scheduled horizon's Riccati kernel (``fmus/common/riccati_kernel.c``, see
    ``fmus/common/kernel.py``) under the name the kernel's loader looks for; every FMU ships it
    beside its copy of ``fmus/common``."""
    if str(HERE.parent) not in sys.path:
        sys.path.insert(0, str(HERE.parent))
    from fmus.common import kernel
    return _compile("riccati_kernel", kernel.SOURCE, kernel.library_name()[len("riccati_kernel-"):-3], out_dir,
                    ["-lm", "-lpthread"])


def libpython_path() -> str:
    """The shared libpython of the build interpreter ('' when it has none, e.g. static)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("LDLIBRARY"), sysconfig.get_config_var("INSTSONAME")):
        if name and ".so" in name and (Path(libdir) / name).is_file():
            return str(Path(libdir) / name)
    return ""


def site_dirs() -> list[str]:
    """The site-packages of the build environment (the venv), purelib first."""
    paths = sysconfig.get_paths()
    dirs = []
    for key in ("purelib", "platlib"):
        if paths.get(key) and paths[key] not in dirs:
            dirs.append(paths[key])
    return dirs


def python_txt() -> bytes:
    """``resources/python.txt``: where a native host finds Python (overridable, see docs)."""
    lines = [
        "# Written by build/native.py: the Python the FMU was built with. A native (non-Python)",
        "# host loads it; TAKEOVER_FMU_LIBPYTHON, TAKEOVER_FMU_PYTHONHOME and",
        "# TAKEOVER_FMU_SITE_PACKAGES override these values (docs/native_hosts.md).",
        f"version={sys.version_info.major}.{sys.version_info.minor}",
        f"libpython={libpython_path()}",
        f"home={sys.base_prefix}",
        *(f"site={d}" for d in site_dirs()),
        f"modules={' '.join(REQUIRED_MODULES)}",
    ]
    return ("\n".join(lines) + "\n").encode()


def fmu_files(model_id: str, out_dir: Path | str = DEFAULT_OUT) -> dict[str, Path | bytes]:
    """Archive name -> file (or contents) of the native part of one FMU."""
    return {
        f"binaries/linux64/{model_id}.so": compile_front(out_dir),
        "resources/python.txt": python_txt(),
    }


def content_digest() -> str:
    """Everything native that goes into an FMU: the front's sources and compiler, and
    python.txt (it names this machine's Python)."""
    h = hashlib.sha256(source_digest().encode())
    h.update(python_txt())
    return h.hexdigest()
