"""Fixtures of the master's tests: the FMUs built, and mock systems in tmp folders."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mockfmu import MOCK_PLAYER, build_mock  # noqa: E402

MODELS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")


def built(models=MODELS) -> bool:
    return all((ROOT / "build" / "out" / f"{m}.fmu").is_file() for m in models)


@pytest.fixture(scope="session")
def fmus_built():
    """The five FMUs in build/out (built once per session if missing or stale)."""
    subprocess.run([sys.executable, str(ROOT / "build" / "build_fmus.py")], check=True,
                   stdout=subprocess.DEVNULL)
    if not built():
        pytest.skip("not all five FMUs exist yet")
    return ROOT / "build" / "out"


SSD_HEAD = '''<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="mock"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
  xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
  <ssd:System name="mock"><ssd:Elements>
'''
SSD_TAIL = '''  </ssd:Connections></ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="{stop}"><ssd:Annotations>
    <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
      <osp:FixedStepAlgorithm baseStepSize="0.01"/></osp:Algorithm></ssc:Annotation>
  </ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
'''


def mock_ssd(folder: Path, params: dict[str, dict[str, float]] | None = None, stop: float = 1.0,
             extra_connections: str = "", drop: tuple = ()) -> Path:
    """Vehicle + Track + Arbiter (the real FMUs) and two mock players, in ``folder``."""
    params = params or {}
    res = folder / "resources"
    res.mkdir(parents=True, exist_ok=True)
    for model in ("Vehicle", "Track", "Arbiter"):
        shutil.copy(ROOT / "build" / "out" / f"{model}.fmu", res / f"{model}.fmu")
    for name, out in (("MockAdas", "T_A"), ("MockDriver", "T_D")):
        if not (res / f"{name}.fmu").exists():
            build_mock(MOCK_PLAYER.format(name=name, out=out), folder / "build", name.lower())
            shutil.copy(folder / "build" / f"{name}.fmu", res / f"{name}.fmu")
    comps = ""
    for comp, model in (("Track", "Track"), ("Arbiter", "Arbiter"), ("AdasPlayer", "MockAdas"),
                        ("DriverPlayer", "MockDriver"), ("Vehicle", "Vehicle")):
        ps = "".join(f'<ssv:Parameter name="{k}"><ssv:{"Integer" if isinstance(v, int) else "Real"} value="{v}"/>'
                     f'</ssv:Parameter>' for k, v in params.get(comp, {}).items())
        binding = (f'<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                   f'<ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>{ps}</ssv:Parameters>'
                   f'</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>') if ps else ""
        comps += f'    <ssd:Component name="{comp}" source="resources/{model}.fmu">{binding}</ssd:Component>\n'
    conns = [("AdasPlayer", "T_A", "Vehicle", "T_A"), ("DriverPlayer", "T_D", "Vehicle", "T_D"),
             ("Vehicle", "y", "Arbiter", "y"), ("Vehicle", "psi", "Arbiter", "psi"),
             ("Track", "y_ref", "Arbiter", "y_ref"), ("Track", "psi_ref", "Arbiter", "psi_ref")]
    for p in ("AdasPlayer", "DriverPlayer"):
        conns += [("Vehicle", "y", p, "y"), ("Vehicle", "psi", p, "psi"), ("Track", "y_ref", p, "y_ref"),
                  ("Arbiter", "alpha", p, "alpha")]
    text = SSD_HEAD + comps + "  </ssd:Elements><ssd:Connections>\n"
    for c in conns:
        if c not in drop:
            text += (f'    <ssd:Connection startElement="{c[0]}" startConnector="{c[1]}" '
                     f'endElement="{c[2]}" endConnector="{c[3]}"/>\n')
    text += extra_connections + SSD_TAIL.format(stop=stop)
    (folder / "SystemStructure.ssd").write_text(text)
    return folder / "SystemStructure.ssd"


@pytest.fixture(scope="session")
def mock_dir(tmp_path_factory):
    subprocess.run([sys.executable, str(ROOT / "build" / "build_fmus.py"), "vehicle", "track", "arbiter"],
                   check=True, stdout=subprocess.DEVNULL)
    folder = tmp_path_factory.mktemp("mock")
    mock_ssd(folder)
    return folder


@pytest.fixture(scope="session")
def runner(fmus_built):
    """One Runner for the session: the FMUs are loaded once and reset between runs (a second
    load of the player FMUs in one process is not possible, see docs/master.md)."""
    from cosim.run import Runner
    r = Runner()
    yield r
    r.close()


def run_cli(*args, cwd=None, timeout=120):
    """``python -m cosim ARGS`` in a child process; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout)
