"""Give one FMU one bad parameter value in another master and report what arrives.

    python bad_value_child.py libcosim|ecos FMU INSTANCE VARIABLE VR TYPE VALUE [VARIABLE VR TYPE VALUE ...]

Prints ``STATUS <ok|failed>`` (whether the master's initialisation or first steps failed)
after whatever the master printed of the FMU's messages (libcosim and Ecos write them to
their own log, on stdout/stderr). Run in a child process (one Python FMU set per process,
Ecos with LD_LIBRARY_PATH on the venv's lib/).
"""
import sys


def libcosim(fmu, name, values):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=10_000_000)  # 10 ms in ns
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name=name))
    for var, vr, kind, value in values:
        if kind == "Integer":
            ex.integer_initial_value(i, vr, int(value))
        else:
            ex.real_initial_value(i, vr, float(value))
    try:
        return bool(ex.step(5))
    except Exception as e:
        print(f"exception: {e}", flush=True)
        return False


def ecos(fmu, name, values):
    from ecospy import EcosSimulation, EcosSimulationStructure
    from ecospy.lib import EcosLib
    EcosLib.set_log_level("debug")  # Ecos logs every FMU message at debug level, whatever its status
    structure = EcosSimulationStructure()
    structure.add_model(name, fmu)
    structure.add_parameter_set("bad", {f"{name}::{var}": int(value) if kind == "Integer" else float(value)
                                        for var, vr, kind, value in values})
    sim = EcosSimulation(structure=structure, step_size=0.01)
    try:
        if not sim.init(parameter_set="bad"):
            print(f"init failed: {EcosLib.get_last_error()}", flush=True)
            return False
        sim.step(5)
        return True
    except Exception as e:
        print(f"exception: {e}", flush=True)
        return False


if __name__ == "__main__":
    master, fmu, name = sys.argv[1:4]
    rest = sys.argv[4:]
    values = [(rest[k], int(rest[k + 1]), rest[k + 2], rest[k + 3]) for k in range(0, len(rest), 4)]
    ok = {"libcosim": libcosim, "ecos": ecos}[master](fmu, name, values)
    sys.stdout.flush()
    print(f"STATUS {'ok' if ok else 'failed'}", flush=True)
