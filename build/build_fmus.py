"""Package every FMU under ``fmus/`` into ``build/out/<Model>.fmu`` (pythonfmu 0.7).

    python build/build_fmus.py            # build what changed
    python build/build_fmus.py --force    # rebuild all
    python build/build_fmus.py --list     # the FMUs this step knows

Each FMU folder ``fmus/<name>/`` holds one facade script ``<name>_fmu.py`` with one
``Slave`` subclass (the FMU's model identifier is the class name). The archive holds:

* ``modelDescription.xml`` written by the facade's ``to_xml`` (units, ModelStructure);
* ``resources/``: the facade script, the ``fmus`` package reduced to ``fmus/common`` and
  the FMU's own folder (its core), pythonfmu's Python side, ``slavemodule.txt``. The
  package is bundled under a private name, ``_takeover_<hash>`` (and the facade script as
  ``<name>_fmu_<hash>.py``), with its imports rewritten: Python imports a module once per
  process, so under the plain name every FMU in a process would run whichever copy of
  ``fmus`` was imported first (the project's own, in our master), not the code it ships;
* ``binaries/linux64/<Model>.so``: the native library (``build/native.py``), which starts
  Python when the host is not Python and calls the Python facade through the CPython C API
  (glibc 2.17 or newer); ``resources/python.txt`` names the build's Python;
* ``resources/<package>/common/riccati_kernel-<hash>.so``: the scheduled horizon's Riccati
  integration compiled (``fmus/common/kernel.py`` loads it; glibc 2.17 and libm only).

An FMU is rebuilt only when a hash of everything that goes into it changes; the hash
sits beside the FMU as ``<Model>.fmu.sha256``. With all of them it compiles the master's
native tick, ``build/out/native/stepper-<hash>.so`` (``takeover/engine/stepper.py``).
"""
from __future__ import annotations

import argparse
import hashlib
import re
import importlib
import inspect
import sys
import time
import uuid
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import tostring

ROOT = Path(__file__).resolve().parents[1]
FMUS = ROOT / "fmus"
OUT = ROOT / "build" / "out"
sys.path.insert(0, str(ROOT))

import pythonfmu  # noqa: E402
sys.path.insert(0, str(Path(__file__).resolve().parent))
import native  # noqa: E402  (build/native.py: the front library)
from fmus.common import kernel  # noqa: E402  (the Riccati kernel's name)
from pythonfmu.fmi2slave import Fmi2Slave  # noqa: E402

PYTHONFMU = Path(pythonfmu.__file__).parent
GUID_NAMESPACE = uuid.UUID("6f1c3a52-2f43-4f0e-9d7e-0c4b7b5e8a11")

#: capability flags written into <CoSimulation> (they say what the FMUs really do)
CAPABILITIES = {
    "needsExecutionTool": "true",  # a Python interpreter with numpy and scipy is needed
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "canNotUseMemoryManagementFunctions": "true",
}


def _sources(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix in {".py", ".c", ".csv", ".json", ".txt"}
                  and "__pycache__" not in p.parts and not p.name.startswith("test_"))


def fmu_folders() -> list[Path]:
    """The FMU folders: every ``fmus/<name>/`` holding a ``<name>_fmu.py`` facade."""
    return sorted(p for p in FMUS.iterdir() if (p / f"{p.name}_fmu.py").is_file())


def facade_class(folder: Path) -> type:
    module = importlib.import_module(f"fmus.{folder.name}.{folder.name}_fmu")
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
               if issubclass(c, Fmi2Slave) and c.__module__ == module.__name__]
    if len(classes) != 1:
        raise SystemExit(f"{folder}: expected one FMU class in {folder.name}_fmu.py, found {classes}")
    return classes[0]


def payload(folder: Path) -> dict[str, Path]:
    """Archive name -> source file, for everything the FMU ships besides its XML."""
    files: dict[str, Path] = {f"resources/{folder.name}_fmu.py": folder / f"{folder.name}_fmu.py",
                              "resources/fmus/__init__.py": FMUS / "__init__.py"}
    for pkg in (FMUS / "common", folder):
        for src in _sources(pkg):
            files[f"resources/fmus/{src.relative_to(FMUS).as_posix()}"] = src
    for src in sorted(PYTHONFMU.glob("*.py")):
        files[f"resources/pythonfmu/{src.name}"] = src
    return files


_IMPORT_FMUS = re.compile(r"^(\s*(?:from|import)\s+)fmus(?=[.\s])", re.M)


def private_names(folder: Path, digest: str) -> tuple[str, str]:
    """(package, slave module) names under which an FMU ships its code."""
    return f"_takeover_{digest[:12]}", f"{folder.name}_fmu_{digest[:12]}"


def bundled(arc: str, src: Path, package: str, module: str) -> tuple[str, bytes]:
    """The archive name and content of one payload file in the FMU's private package."""
    data = src.read_bytes()
    if arc.startswith("resources/fmus/"):
        arc = f"resources/{package}/" + arc[len("resources/fmus/"):]
    elif arc.startswith("resources/") and arc.endswith("_fmu.py") and "/" not in arc[len("resources/"):]:
        arc = f"resources/{module}.py"
    else:
        return arc, data  # pythonfmu's own files
    if src.suffix == ".py":
        data = _IMPORT_FMUS.sub(lambda m: m.group(1) + package, data.decode()).encode()
    return arc, data


def content_hash(files: dict[str, Path]) -> str:
    h = hashlib.sha256()
    for arc, src in sorted(files.items()):
        h.update(arc.encode())
        h.update(src.read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(native.content_digest().encode())  # front sources and compiler, python.txt
    return h.hexdigest()


def model_description(cls: type, digest: str) -> bytes:
    instance = cls(instance_name="build", resources=str(FMUS))
    instance.guid = uuid.uuid5(GUID_NAMESPACE, digest)
    xml = instance.to_xml()
    cosim = xml.find("CoSimulation")
    for key, value in CAPABILITIES.items():
        cosim.set(key, value)
    return parseString(tostring(xml, "UTF-8")).toprettyxml(encoding="UTF-8")


def build_one(folder: Path, force: bool = False) -> tuple[Path, bool]:
    """Build one FMU; returns its path and whether it was (re)built."""
    cls = facade_class(folder)
    model_id = cls.__name__
    files = payload(folder)
    digest = content_hash(files)
    target = OUT / f"{model_id}.fmu"
    stamp = target.with_suffix(".fmu.sha256")
    if not force and target.exists() and stamp.exists() and stamp.read_text().strip() == digest:
        return target, False
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description(cls, digest))
        package, module = private_names(folder, digest)
        for arc, src in files.items():
            z.writestr(*bundled(arc, src, package, module))
        z.writestr("resources/slavemodule.txt", module)
        # the compiled Riccati kernel beside the package's kernel.py, which loads it
        z.write(native.compile_kernel(), f"resources/{package}/common/{kernel.library_name()}")
        for arc, src in native.fmu_files(model_id).items():
            z.writestr(arc, src) if isinstance(src, bytes) else z.write(src, arc)
    tmp.replace(target)
    stamp.write_text(digest + "\n")
    return target, True


def build_all(force: bool = False, only: list[str] | None = None, quiet: bool = False) -> list[Path]:
    built = []
    for folder in fmu_folders():
        if only and folder.name not in only:
            continue
        t0 = time.perf_counter()
        path, rebuilt = build_one(folder, force)
        if not quiet:
            what = f"built in {time.perf_counter() - t0:.2f} s" if rebuilt else "up to date"
            print(f"{path.relative_to(ROOT)}: {what}")
        built.append(path)
    if not only:  # with every FMU, the master's native tick (takeover/engine/stepper.py)
        stepper = native.compile_stepper()
        if not quiet:
            print(f"{stepper.relative_to(ROOT)}: the master's native tick")
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="FMU folders to build (default: all)")
    parser.add_argument("--force", action="store_true", help="rebuild even if unchanged")
    parser.add_argument("--list", action="store_true", help="list the FMU folders and exit")
    args = parser.parse_args(argv)
    if args.list:
        for folder in fmu_folders():
            print(f"{folder.name}: {facade_class(folder).__name__}")
        return 0
    build_all(args.force, args.names or None)
    if not args.names and all((OUT / f"{m}.fmu").is_file() for m in ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")):
        from pack_ssp import pack_ssp  # build/pack_ssp.py: build/out/takeover.ssp
        print(f"{pack_ssp().relative_to(ROOT)}: packed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
