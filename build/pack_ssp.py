"""Pack the takeover system as a standard SSP archive: ``build/out/takeover.ssp``.

    python build/pack_ssp.py                  # after build/build_fmus.py
    python build/pack_ssp.py --ssd path/to/SystemStructure.ssd --out x.ssp

The archive (a zip) holds ``SystemStructure.ssd`` at its root, every ``.ssv`` parameter set
beside it, and the FMUs the .ssd names (``resources/<Model>.fmu``) taken from
``build/out/``. It loads in libcosim (``CosimExecution.from_ssp_file``) and in our master
(``takeover run --system build/out/takeover.ssp``).
"""
from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SSD = ROOT / "cosim" / "systems" / "takeover" / "SystemStructure.ssd"
OUT = ROOT / "build" / "out"
NS_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"


def pack_ssp(ssd: Path = SSD, target: Path = OUT / "takeover.ssp", fmu_dir: Path = OUT) -> Path:
    ssd, target, fmu_dir = Path(ssd), Path(target), Path(fmu_dir)
    root = ET.parse(ssd).getroot()
    sources = sorted({c.get("source") for c in root.iter(f"{{{NS_SSD}}}Component")})
    ssv = sorted({b.get("source") for b in root.iter(f"{{{NS_SSD}}}ParameterBinding") if b.get("source")})
    missing = [s for s in sources if not (fmu_dir / Path(s).name).is_file()]
    if missing:
        raise SystemExit(f"pack_ssp: {', '.join(missing)} not in {fmu_dir}; run build/build_fmus.py first")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".ssp.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(ssd, "SystemStructure.ssd")
        for s in ssv:
            z.write(ssd.parent / s, s)
        for s in sources:
            z.write(fmu_dir / Path(s).name, s)
    tmp.replace(target)
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ssd", type=Path, default=SSD, help="the SystemStructure.ssd to pack")
    parser.add_argument("--out", type=Path, default=OUT / "takeover.ssp", help="the archive to write")
    parser.add_argument("--fmus", type=Path, default=OUT, help="folder holding the FMUs")
    args = parser.parse_args(argv)
    path = pack_ssp(args.ssd, args.out, args.fmus)
    print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: packed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
