"""The system description: an SSP 1.0 ``SystemStructure.ssd`` (+ ``.ssv`` parameter sets).

The .ssd is the one place where the co-simulated system is written down: the components
(FMUs), every connection and the parameter values (inline ``ssd:ParameterValues`` or
``.ssv`` files referenced by ``ssd:ParameterBinding source="..."``). This module reads it
into small attrs classes and validates it against each FMU's modelDescription, so that a
mistake is reported as one line naming the file and the problem:

    >>> system = read_ssd("takeover/systems/takeover/SystemStructure.ssd")
    >>> system.validate()          # checks names against the FMUs' modelDescription.xml

FMU sources are written as in an .ssp archive, ``resources/<Model>.fmu`` relative to the
.ssd. When the .ssd is read from the repository (``takeover/systems/takeover/``), that file is
not there: the FMU is then looked up by its file name in each folder of the FMU search
path, which is ``$TAKEOVER_FMU_PATH`` (``os.pathsep``-separated) followed by the
repository's ``build/out/`` (where ``build/build_fmus.py`` writes the FMUs).
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import stat
import weakref
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Optional

import attrs
import numpy as np

from ..paths import BUILD_OUT, DEFAULT_SSD
from . import tempdirs
from .archive import check_archive, extract  # noqa: F401  (check_archive is part of this API)
from .errors import SystemDescriptionError

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
TYPES = ("Real", "Integer", "Boolean", "String")






@attrs.define
class ParameterValue:
    name: str
    type: str  # Real | Integer | Boolean | String
    value: Any
    origin: str = ""  # file the value comes from (for messages and `info`)


@attrs.define
class Connector:
    name: str
    kind: str  # input | output | parameter | calculatedParameter | inout
    type: Optional[str] = None


@attrs.define
class Component:
    name: str
    source: str  # as written in the .ssd
    connectors: dict[str, Connector] = attrs.field(factory=dict)
    parameters: dict[str, ParameterValue] = attrs.field(factory=dict)
    fmu_path: Optional[Path] = None  # resolved file, None if not found
    model_description: Any = None  # fmpy ModelDescription, read on validate()

    def variables(self) -> dict:
        return {v.name: v for v in self.model_description.modelVariables}


@attrs.define
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    @property
    def source(self) -> str:
        return f"{self.start_element}.{self.start_connector}"

    @property
    def target(self) -> str:
        return f"{self.end_element}.{self.end_connector}"


@attrs.define
class System:
    name: str
    path: Path  # the .ssd file
    components: dict[str, Component]
    connections: list[Connection]
    step_size: float = 0.01
    start_time: float = 0.0
    stop_time: Optional[float] = None
    validated: bool = False
    archive: Optional[Path] = None  #: the .ssp this system was unpacked from, if any
    _cleanup: Any = attrs.field(default=None, repr=False)  #: removes the unpacked .ssp

    def close(self) -> None:
        """Remove the folder an .ssp was unpacked into (also done when the System is
        garbage-collected, and at exit)."""
        if self._cleanup is not None:
            self._cleanup()

    def __enter__(self) -> "System":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def shown(self, path) -> str:
        """``path`` for messages: a file of an unpacked .ssp as ``<the .ssp>!<member>``, not
        in the temporary folder it was unpacked into."""
        if self.archive is not None:
            try:
                return f"{self.archive}!{Path(path).resolve().relative_to(self.path.parent.resolve()).as_posix()}"
            except ValueError:
                pass
        return str(path)

    @property
    def step_ns(self) -> int:
        """The communication step in integer nanoseconds (libcosim's time unit)."""
        return int(round(self.step_size * 1e9))

    def validate(self) -> "System":
        validate(self)
        return self

    def parameter(self, component: str, name: str):
        return self.components[component].parameters[name].value

    def fingerprint(self) -> str:
        """A digest of what a run of this system computes with: every component's FMU (its
        GUID, which the build derives from the FMU's content), parameter values, the
        connections and the time grid. Stored results are valid while it stays the same."""
        if not self.validated:
            self.validate()
        h = hashlib.sha256(f"{self.step_ns}|{self.start_time!r}|{self.stop_time!r}".encode())
        for name in sorted(self.components):
            c = self.components[name]
            h.update(f"|{name}|{c.model_description.guid}".encode())
            for p in sorted(c.parameters):
                h.update(f"|{p}={c.parameters[p].value!r}".encode())
        for conn in sorted((c.source, c.target) for c in self.connections):
            h.update(f"|{conn[0]}>{conn[1]}".encode())
        return h.hexdigest()[:16]


# ------------------------------------------------------------------------- time grid
#: the shortest and longest communication step [s]: a whole number of nanoseconds (the grid
#: is integer nanoseconds, as in libcosim), at most an hour
STEP_RANGE = (1e-9, 3600.0)


def check_time_grid(step: float, start: float, stop: Optional[float]) -> None:
    """ValueError (naming the value) unless ``step``, ``start`` and ``stop`` make a time grid:
    finite, a step of whole nanoseconds within :data:`STEP_RANGE`, at least one step long."""
    if not (isinstance(step, float) and math.isfinite(step) and STEP_RANGE[0] <= step <= STEP_RANGE[1]):
        raise ValueError(f"baseStepSize = {step!r} s: must be between 1e-9 s and 3600 s")
    ns = round(step * 1e9)
    if abs(ns - step * 1e9) > 1e-6 * step * 1e9:
        raise ValueError(f"baseStepSize = {step!r} s is not a whole number of nanoseconds")
    if not math.isfinite(start) or abs(start) > 1e9:
        raise ValueError(f"startTime = {start!r} s: must be a finite number within +-1e9 s")
    if stop is not None:
        if not math.isfinite(stop):
            raise ValueError(f"stopTime = {stop!r} s: must be a finite number")
        if stop - start < step * (1 - 1e-9):
            raise ValueError(f"stopTime = {stop!r} s leaves less than one step of {step!r} s after "
                             f"startTime = {start!r} s")


# ---------------------------------------------------------------------------- parsing
def _err(path, message: str) -> SystemDescriptionError:
    return SystemDescriptionError(f"{path}: {message}")


def _parse_xml(path: Path) -> ET.Element:
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # a FIFO would block, a device never end
            raise _err(path, "is not a regular file")
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise _err(path, "file not found") from None
    except ET.ParseError as e:
        raise _err(path, f"malformed XML: {e}") from None
    except OSError as e:
        raise _err(path, f"cannot read: {e.strerror or e}") from None


#: xs:double and xs:int as XML Schema writes them (ASCII digits only: no ``1_600``, no other
#: scripts' digits, no surrounding blanks), which is what an .ssv holds
_XS_DOUBLE = re.compile(r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|INF)|NaN")
_XS_INT = re.compile(r"[+-]?[0-9]+")
INT32 = (-2 ** 31, 2 ** 31 - 1)


def parse_value(text: str, type_: str):
    """``text`` as a value of the FMI type ``type_``, read as XML Schema reads it (xs:double,
    xs:int, xs:boolean); ValueError naming the text otherwise."""
    if type_ == "Real":
        if not _XS_DOUBLE.fullmatch(text):
            raise ValueError(text)
        return float(text.replace("INF", "inf"))
    if type_ == "Integer":
        if not _XS_INT.fullmatch(text) or len(text) > 12:
            raise ValueError(text)
        return int(text)
    if type_ == "Boolean":
        if text in ("true", "1"):
            return True
        if text in ("false", "0"):
            return False
        raise ValueError(text)
    return text


def _convert(path, type_: str, raw: Optional[str], what: str):
    if raw is None:
        raise _err(path, f"{what}: missing value attribute")
    try:
        return parse_value(raw.strip(" \t\r\n") if type_ != "String" else raw, type_)
    except ValueError:
        raise _err(path, f"{what}: {raw[:40]!r} is not a valid {type_}") from None


def parse_parameter_set(node: ET.Element, path: Path) -> dict[str, ParameterValue]:
    """The parameters of one ``ssv:ParameterSet`` element."""
    if node.tag != f"{{{NS['ssv']}}}ParameterSet":
        raise _err(path, f"expected an ssv:ParameterSet element, found <{node.tag}>")
    out: dict[str, ParameterValue] = {}
    params = node.find("ssv:Parameters", NS)
    for p in ([] if params is None else params.findall("ssv:Parameter", NS)):
        name = p.get("name")
        if not name:
            raise _err(path, "ssv:Parameter without a name")
        typed = [c for c in p if c.tag.split("}")[-1] in TYPES]
        if len(typed) != 1:
            raise _err(path, f"parameter {name}: expected one of ssv:{'/'.join(TYPES)}")
        type_ = typed[0].tag.split("}")[-1]
        if name in out:
            raise _err(path, f"parameter {name} is given twice")
        out[name] = ParameterValue(name, type_, _convert(path, type_, typed[0].get("value"),
                                                         f"parameter {name}"), str(path.name))
    return out


def read_ssv(path: Path) -> dict[str, ParameterValue]:
    return parse_parameter_set(_parse_xml(path), path)


def fmu_search_path() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("TAKEOVER_FMU_PATH", "").split(os.pathsep) if p]
    return extra + [BUILD_OUT]


#: set to 1 to let a system description reference files outside its folder or archive
ALLOW_EXTERNAL = "TAKEOVER_ALLOW_EXTERNAL_FILES"


def external_allowed() -> bool:
    return os.environ.get(ALLOW_EXTERNAL, "") == "1"


def inside(root: Path, reference: str, what: str, where) -> Path:
    """``root / reference``, refused (SystemDescriptionError naming ``what``) if it leads out
    of ``root`` (``..``, an absolute path, a symbolic link out) unless the user allows
    external files (``TAKEOVER_ALLOW_EXTERNAL_FILES=1``)."""
    candidate = root / reference
    if external_allowed():
        return candidate
    base = root.resolve()
    target = candidate.resolve()
    if target != base and base not in target.parents:
        raise _err(where, f"{what} {reference!r} points outside the system's folder or archive; only "
                          f"files inside it are read (set {ALLOW_EXTERNAL}=1 to allow others)")
    return candidate


def resolve_fmu(ssd_dir: Path, source: str, search: Optional[list[Path]] = None,
                where=None) -> Optional[Path]:
    """The FMU file for ``source``: inside the .ssd's folder first, then by name on the search
    path (the folders the user configured: ``$TAKEOVER_FMU_PATH`` and build/out)."""
    candidate = inside(ssd_dir, source, "component source", where or ssd_dir)
    if candidate.is_file():
        return candidate.resolve()
    name = Path(source).name
    for folder in (fmu_search_path() if search is None else search):
        if (folder / name).is_file():
            return (folder / name).resolve()
    return None


def read_ssd(path, fmu_search: Optional[list[Path]] = None) -> System:
    """Read a ``SystemStructure.ssd`` (or a folder holding one, or an unpacked .ssp)."""
    path = Path(path)
    if path.is_dir():
        path = path / "SystemStructure.ssd"
    if path.suffix == ".ssp":
        raise _err(path, "read an .ssp archive with read_ssp()")
    root = _parse_xml(path)
    if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
        raise _err(path, f"root element is <{root.tag.split('}')[-1]}>, expected "
                         "ssd:SystemStructureDescription (namespace " + NS["ssd"] + ")")
    system_node = root.find("ssd:System", NS)
    if system_node is None:
        raise _err(path, "no ssd:System element")
    components: dict[str, Component] = {}
    elements = system_node.find("ssd:Elements", NS)
    for node in ([] if elements is None else list(elements)):
        tag = node.tag.split("}")[-1]
        if tag != "Component":
            raise _err(path, f"element <{tag}> is not supported (only ssd:Component; no nested systems)")
        name, source = node.get("name"), node.get("source")
        if not name or not source:
            raise _err(path, "ssd:Component needs a name and a source")
        if name in components:
            raise _err(path, f"component {name} is declared twice")
        comp = Component(name, source)
        conns = node.find("ssd:Connectors", NS)
        for c in ([] if conns is None else conns.findall("ssd:Connector", NS)):
            typed = [t.tag.split("}")[-1] for t in c if t.tag.split("}")[-1] in TYPES]
            comp.connectors[c.get("name")] = Connector(c.get("name"), c.get("kind", ""),
                                                       typed[0] if typed else None)
        bindings = node.find("ssd:ParameterBindings", NS)
        for b in ([] if bindings is None else bindings.findall("ssd:ParameterBinding", NS)):
            if b.get("prefix"):
                raise _err(path, f"component {name}: ParameterBinding prefix is not supported")
            src = b.get("source")
            if src:
                ssv = inside(path.parent, src, f"component {name}: ParameterBinding source", path)
                values = read_ssv(ssv)
            else:
                pv = b.find("ssd:ParameterValues", NS)
                pset = None if pv is None else pv.find("ssv:ParameterSet", NS)
                if pset is None:
                    raise _err(path, f"component {name}: ParameterBinding with neither a source "
                                     "nor inline ssd:ParameterValues/ssv:ParameterSet")
                values = parse_parameter_set(pset, path)
                for v in values.values():
                    v.origin = path.name
            comp.parameters.update(values)  # later bindings win (SSP: bindings apply in order)
        comp.fmu_path = resolve_fmu(path.parent, source, fmu_search, where=path)
        components[name] = comp
    if not components:
        raise _err(path, "the system has no components")
    connections = []
    conns = system_node.find("ssd:Connections", NS)
    for c in ([] if conns is None else conns.findall("ssd:Connection", NS)):
        keys = ("startElement", "startConnector", "endElement", "endConnector")
        vals = [c.get(k) for k in keys]
        if not all(vals):
            raise _err(path, f"ssd:Connection needs {', '.join(keys)} (got {dict(zip(keys, vals))})")
        connections.append(Connection(*vals))
    step, start, stop = 0.01, 0.0, None
    exp = root.find("ssd:DefaultExperiment", NS)
    if exp is not None:
        start = _convert(path, "Real", exp.get("startTime", "0"), "DefaultExperiment startTime")
        if "stopTime" in exp.attrib:
            stop = _convert(path, "Real", exp.get("stopTime"), "DefaultExperiment stopTime")
        algo = exp.find(".//osp:FixedStepAlgorithm", NS)
        if algo is None or algo.get("baseStepSize") is None:
            raise _err(path, "DefaultExperiment has no osp:FixedStepAlgorithm baseStepSize annotation")
        step = _convert(path, "Real", algo.get("baseStepSize"), "baseStepSize")
        try:
            check_time_grid(step, start, stop)
        except ValueError as e:
            raise _err(path, f"DefaultExperiment: {e}") from None
    return System(system_node.get("name") or path.stem, path, components, connections, step, start, stop)


def read_ssp(path, into: Path) -> System:
    """Unpack an .ssp archive into the folder ``into`` and read its SystemStructure.ssd.
    Messages name the archive and the member (``system.ssp!vehicle.ssv``), not ``into``."""
    path = Path(path)
    names = check_archive(path, "SSP")
    if "SystemStructure.ssd" not in names:
        raise _err(path, "no SystemStructure.ssd at the root of the archive")
    with _named_in(path, into):
        extract(path, into, "SSP")
        system = read_ssd(Path(into) / "SystemStructure.ssd", fmu_search=[])
    system.archive = path
    return system


class _named_in:
    """Rewrites the unpacked folder ``into`` to ``<archive>!`` in the messages raised inside."""

    def __init__(self, archive: Path, into: Path):
        self.archive, self.into = archive, Path(into)

    def __enter__(self):
        return self

    def __exit__(self, kind, e, tb):
        if isinstance(e, SystemDescriptionError):
            text = str(e)
            for folder in {str(self.into), str(self.into.resolve())}:
                text = text.replace(folder + os.sep, f"{self.archive}!").replace(folder, str(self.archive))
            raise SystemDescriptionError(text) from None
        return False


def load_system(path=None) -> System:
    """Read and validate a system: an .ssd, a folder holding one (default: the repository's)."""
    return read_ssd(DEFAULT_SSD if path is None else path).validate()


def open_system(path=None) -> System:
    """A validated System from an .ssd, a folder holding one, an .ssp or None (the
    repository's). An .ssp is unpacked into a new temporary folder that
    :meth:`System.close` (or ``with open_system(...)``), garbage collection or the end of the
    process removes; on an error it is removed at once."""
    if path is not None and str(path).endswith(".ssp"):
        into = tempdirs.make("ssp")
        try:
            system = read_ssp(path, into)
            with _named_in(Path(path), into):
                system.validate()
        except BaseException:
            shutil.rmtree(into, ignore_errors=True)
            raise
        system._cleanup = weakref.finalize(system, shutil.rmtree, str(into), True)
        return system
    return load_system(path)


# -------------------------------------------------------------------------- validation
def _fmi_type(var) -> str:
    return {"Enumeration": "Integer"}.get(var.type, var.type)


def validate(system: System) -> None:
    """Check the system against the FMUs' model descriptions; raise SystemDescriptionError on a problem."""
    from fmpy import read_model_description

    path = system.path
    for comp in system.components.values():
        if comp.fmu_path is None:
            raise _err(path, f"component {comp.name}: FMU {comp.source} not found (looked next to the "
                             f".ssd and in {', '.join(str(p) for p in fmu_search_path())}); "
                             "build the FMUs with `python build/build_fmus.py` (or `make fmus`)")
        if comp.model_description is None:
            try:
                check_archive(comp.fmu_path, "FMU")
            except SystemDescriptionError as e:
                raise _err(path, f"component {comp.name}: {e}") from None
            try:
                comp.model_description = read_model_description(str(comp.fmu_path))
            except Exception as e:
                raise _err(path, f"component {comp.name}: cannot read {comp.fmu_path}: {e}") from None
        md = comp.model_description
        if md.coSimulation is None:
            raise _err(path, f"component {comp.name}: {comp.fmu_path.name} is not a co-simulation FMU")
        variables = comp.variables()
        for conn in comp.connectors.values():
            var = variables.get(conn.name)
            if var is None:
                raise _err(path, f"component {comp.name}: connector {conn.name} is not a variable of "
                                 f"{comp.fmu_path.name}")
            if conn.kind in ("input", "output") and var.causality != conn.kind:
                raise _err(path, f"component {comp.name}: connector {conn.name} is declared {conn.kind} "
                                 f"but the FMU's variable is {var.causality}")
            if conn.type and conn.type != _fmi_type(var):
                raise _err(path, f"component {comp.name}: connector {conn.name} is declared {conn.type} "
                                 f"but the FMU's variable is {_fmi_type(var)}")
        for p in comp.parameters.values():
            var = variables.get(p.name)
            if var is None:
                raise _err(path, f"component {comp.name}: unknown parameter {p.name} (from {p.origin}); "
                                 f"{comp.fmu_path.name} has no such variable")
            if var.causality not in ("parameter", "input"):
                raise _err(path, f"component {comp.name}: {p.name} (from {p.origin}) is an {var.causality}, "
                                 "not a parameter")
            if p.type != _fmi_type(var):
                if p.type == "Integer" and _fmi_type(var) == "Real":
                    p.type, p.value = "Real", float(p.value)
                else:
                    raise _err(path, f"component {comp.name}: parameter {p.name} (from {p.origin}) is given "
                                     f"as {p.type} but the FMU's variable is {_fmi_type(var)}")
            problem = out_of_bounds(var, p.value)
            if problem:
                raise _err(path, f"component {comp.name}: parameter {p.name} (from {p.origin}) {problem}")
    targets: dict[str, Connection] = {}
    for c in system.connections:
        for end, elem, connector in (("start", c.start_element, c.start_connector),
                                     ("end", c.end_element, c.end_connector)):
            comp = system.components.get(elem)
            if comp is None:
                raise _err(path, f"connection {c.source} -> {c.target}: unknown component {elem}")
            var = comp.variables().get(connector)
            if var is None:
                raise _err(path, f"connection {c.source} -> {c.target}: {elem} has no variable {connector}")
            want = "output" if end == "start" else "input"
            if var.causality != want:
                raise _err(path, f"connection {c.source} -> {c.target}: {elem}.{connector} is an "
                                 f"{var.causality}, the {end} of a connection must be an {want}")
        sv = system.components[c.start_element].variables()[c.start_connector]
        tv = system.components[c.end_element].variables()[c.end_connector]
        if _fmi_type(sv) != _fmi_type(tv):
            raise _err(path, f"connection {c.source} -> {c.target}: type {_fmi_type(sv)} -> {_fmi_type(tv)}")
        if c.target in targets:
            raise _err(path, f"input {c.target} is connected twice (from {targets[c.target].source} "
                             f"and {c.source})")
        targets[c.target] = c
    for comp in system.components.values():
        for var in comp.model_description.modelVariables:
            if var.causality == "input" and f"{comp.name}.{var.name}" not in targets:
                raise _err(path, f"input {comp.name}.{var.name} is not connected")
    system.validated = True


def out_of_bounds(var, value) -> Optional[str]:
    """Why ``value`` is not allowed for the FMU variable ``var`` by its modelDescription
    (non-finite Real, an Integer outside 32 bits, below min, above max), or None. (Stricter
    rules, e.g. a mass > 0 where min = 0, are the FMU's: it refuses the value when it is set.)
    A String parameter named ``*_file`` names a file the FMU reads (``Track.table_file``): it
    must be a relative path that stays where the FMU looks (no ``..``, not absolute) unless the
    user allows external files (``TAKEOVER_ALLOW_EXTERNAL_FILES=1``)."""
    if isinstance(value, str):
        if var.name.endswith("_file") and value and not external_allowed():
            parts = Path(value).parts
            if Path(value).is_absolute() or ".." in parts or value.startswith("~"):
                return (f"= {value[:80]!r} is a file outside the FMU's resources and the system's folder; "
                        f"set {ALLOW_EXTERNAL}=1 to allow it")
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if isinstance(value, float) and not math.isfinite(value):
        return f"= {value!r} is not a finite number"
    if _fmi_type(var) == "Integer" and not INT32[0] <= value <= INT32[1]:
        return f"= {value!r} does not fit a 32-bit FMI Integer"
    for bound, word, bad in ((var.min, "min", lambda v, b: v < b), (var.max, "max", lambda v, b: v > b)):
        if bound is not None:
            try:
                b = float(bound)
            except ValueError:
                continue
            if bad(value, b):
                return f"= {value!r} is {'below' if word == 'min' else 'above'} the FMU's {word} {bound}"
    return None


def typed_value(value, type_: str):
    """``value`` (text, or a number from Python) as the FMI type ``type_``; ValueError if it
    is not one (a bool for a number, 2.5 for an Integer, text that is no xs:double ...)."""
    if isinstance(value, str):
        return parse_value(value.strip() if type_ != "String" else value, type_)
    if type_ == "Real" and isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        return float(value)
    if type_ == "Integer" and isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        return int(value)
    if type_ == "Boolean" and isinstance(value, bool):
        return value
    raise ValueError(value)


# ------------------------------------------------------------------------- overrides
def shared_parameters(system: System) -> dict[str, tuple[str, list[str]]]:
    """name -> (parameter-set file, components) for every parameter that one .ssv (or the
    .ssd's inline values) binds to more than one component."""
    by: dict = {}
    for comp in system.components.values():
        for p in comp.parameters.values():
            by.setdefault((p.name, p.origin), []).append(comp.name)
    return {name: (origin, comps) for (name, origin), comps in by.items() if len(comps) > 1}


def _check_shared(system: System, overrides: dict[str, Any]) -> None:
    shared = shared_parameters(system)
    qualified: dict = {}
    for key, value in overrides.items():
        if "." in key:
            comp, name = key.split(".", 1)
            if name in shared and comp in shared[name][1]:
                qualified.setdefault(name, {})[comp] = value
    for name, given in qualified.items():
        origin, comps = shared[name]
        if set(given) != set(comps) or len({str(v) for v in given.values()}) != 1:
            key = next(iter(given))
            raise SystemDescriptionError(
                f"{key}.{name}={given[key]}: {name} is one value of the system ({origin} binds it to "
                f"{', '.join(comps)}); set it for all with {name}={given[key]}")


def named_value(name: str, value):
    """A strategy, maneuver, solver or profile given by name -> its index (else unchanged)."""
    from .names import index_of_name
    return index_of_name(name, value)


def apply_overrides(system: System, overrides: dict[str, Any]) -> dict[str, dict[str, ParameterValue]]:
    """The parameters per component with ``overrides`` applied (the system is not changed).

    Keys are ``component.name`` or a bare ``name``, which applies to every component whose
    bindings set that parameter (e.g. ``t_S``: the Arbiter and both players). Values may be
    strings (parsed by the FMU variable's type, with the names of :mod:`takeover.engine.names`
    for the enumerated ones: ``Track.maneuver=DLC``) or numbers.

    A parameter that one parameter set binds to several components (the speed, the vehicle
    data, the game's weights, the transition) is one value of the system: an override of it
    on some of those components only is refused, with the name that sets it for all.
    """
    params = {name: dict(c.parameters) for name, c in system.components.items()}
    _check_shared(system, overrides)
    for key, value in overrides.items():
        if "." in key:
            comp_name, name = key.split(".", 1)
            if comp_name not in system.components:
                raise SystemDescriptionError(f"unknown component {comp_name!r} in {key}={value} "
                                   f"(components: {', '.join(system.components)})")
            targets = [comp_name]
        else:
            name = key
            targets = [c for c, p in params.items() if name in p]
            if not targets:
                raise SystemDescriptionError(f"no component binds a parameter {name!r} ({key}={value}); "
                                   "write component.name=value")
        for comp_name in targets:
            comp = system.components[comp_name]
            var = comp.variables().get(name) if comp.model_description is not None else None
            if var is None or var.causality not in ("parameter", "input"):
                known = sorted(v.name for v in comp.model_description.modelVariables
                               if v.causality == "parameter") if comp.model_description else []
                raise SystemDescriptionError(f"{comp_name} has no parameter {name!r} ({key}={value}); "
                                   f"its parameters: {', '.join(known)}")
            type_ = _fmi_type(var)
            try:
                value = named_value(name, value)
            except ValueError as e:
                raise SystemDescriptionError(f"{comp_name}.{name}: {e}") from None
            try:
                v = typed_value(value, type_)
            except (TypeError, ValueError, OverflowError):
                raise SystemDescriptionError(f"{comp_name}.{name}: {str(value)[:40]!r} is not a valid {type_}") from None
            problem = out_of_bounds(var, v)
            if problem:
                raise SystemDescriptionError(f"{comp_name}.{name} {problem}")
            params[comp_name][name] = ParameterValue(name, type_, v, "override")
    return params
