"""The common FMI facade of every FMU in this project (built on pythonfmu's ``Fmi2Slave``).

A facade declares its variables with units, descriptions and ranges, builds its plain
core when initialization ends and calls the core in ``do_step``. Everything FMI-specific
that all five FMUs share lives here, once:

* declaration helpers (:meth:`Slave.parameter`, :meth:`Slave.input`, :meth:`Slave.output`)
  that keep the metadata pythonfmu 0.7 cannot write (units, min/max, output
  dependencies) and a ``to_xml`` that writes a complete modelDescription: UnitDefinitions,
  ModelStructure/Outputs with their direct dependencies and ModelStructure/InitialUnknowns;
* error handling: a bad value never raises into the C layer (pythonfmu turns a Python
  exception into fmi2Fatal and destroys the instance). It is logged with status
  ``error`` and a message naming the variable and the value, the state is left as it
  was, and the call reports failure (``do_step`` returns False; the project's native
  front library turns a call that logged an error into ``fmi2Error``);
* the value buffer: every Real variable (parameter, input, output) lives in one contiguous
  float64 array, ``_fmi_values``, indexed by value reference (the attribute of the same name
  is a property over it). The FMU's native library reads and writes that array directly:
  ``fmi2SetReal`` of inputs and ``fmi2GetReal`` of stored values do not call Python at all;
  outputs computed by a getter (direct feedthrough) are refreshed into it by one call of
  :meth:`Slave._fmi_refresh`. See :meth:`Slave._fmi_bridge` and docs/native_hosts.md;
* the FMU state: ``fmi2GetFMUstate``/``fmi2SetFMUstate`` capture the whole instance
  (the core, clocks, caches and refused parameters included: everything in the instance's
  ``__dict__`` but FMI plumbing and the instance's identity, see :data:`_NOT_STATE`), and
  serialise to bytes that are data, never code (:mod:`.state_codec`: plain values and
  numeric arrays, set back onto a core this FMU rebuilds itself from the state's parameters,
  when the bytes are deserialised: bytes that do not fit are refused by fmi2DeSerializeFMUstate).
"""
from __future__ import annotations

import copy
import math
import sys
import traceback
from typing import Any, Callable, Iterable, Optional
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status
from pythonfmu.enums import Fmi2Initial

from . import state_codec
from .errors import ParameterError
from .units import unit_definitions_xml

Check = Callable[[str, Any], None]

#: Attributes of an instance that are not model state: FMI plumbing (the variables and
#: their getter/setter closures, the log queue, the declarations) and the identity of the
#: instance and of the FMU (its name and resources folder, pythonfmu's descriptive fields).
#: A state set into another instance (a deserialised state in a fresh instance) keeps the
#: receiving instance's name and resources.
_NOT_STATE = frozenset({"vars", "log_queue", "_meta", "_fmi_view", "_fmi_computed",
                        "instance_name", "resources", "visible",
                        "guid", "author", "license", "version", "copyright", "modelName",
                        "description", "default_experiment"})
#: the key under which a state names the FMU class it belongs to (checked on set)
_STATE_OWNER = "__fmu_state_of__"
#: version of the state layout (bump when a facade's attributes change incompatibly)
STATE_FORMAT = 2

#: the kind of each value reference, as the native bridge reads it from _fmi_bridge()
#: (one byte per value reference; keep in step with the KIND_* of build/native/fmi2_front.c)
KIND_NONE, KIND_REAL_INPUT, KIND_REAL_STORED, KIND_REAL_COMPUTED, KIND_REAL_PARAMETER, \
    KIND_INTEGER, KIND_BOOLEAN, KIND_STRING = range(8)
#: flag added to a parameter's kind: fixed, settable only before initialization ends
KIND_FIXED = 0x10


def _value_property(name: str, index: int) -> property:
    """The attribute ``name`` of a facade as a view of slot ``index`` of its value buffer."""
    def get(self):
        return self._fmi_view[index]

    def set(self, value):
        self._fmi_view[index] = value

    get.__qualname__ = get.__name__ = f"get<{name}>"
    set.__qualname__ = set.__name__ = f"set<{name}>"
    return property(get, set, doc=f"{name}: slot {index} of the value buffer")


class SlotRange:
    """A class attribute ``(lo, hi)``: the value buffer's slots of the Real variables ``names``
    (declared consecutively), for a facade's per-step path. Computed by :meth:`Slave.slot_range`
    on the first access (the variables are declared by then) and then stored on the class the
    access came through, so that later reads are plain attribute reads."""

    def __init__(self, names: tuple):
        self.names = tuple(names)

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, instance, owner):
        where = owner.slot_range(self.names)
        setattr(owner, self.name, where)
        return where


class _Meta:
    __slots__ = ("unit", "min", "max", "depends_on", "check", "kind")

    def __init__(self, unit=None, min=None, max=None, depends_on=(), check=None, kind="Real"):
        self.unit, self.min, self.max = unit, min, max
        self.depends_on, self.check, self.kind = tuple(depends_on), check, kind


def check_range(lo: Optional[float] = None, hi: Optional[float] = None, *,
                lo_open: bool = False, hi_open: bool = False, unit: str = "") -> Check:
    """A check that a Real is finite and within ``[lo, hi]`` (``(lo, ...`` with ``lo_open``).
    Its ``bounds`` attribute gives :meth:`Slave.parameter` the min/max it may advertise."""

    def check(name: str, value: Any) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ParameterError(name, value, "must be a finite number")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise ParameterError(name, value, f"must be {'>' if lo_open else '>='} {lo:g} {unit}".rstrip())
        if hi is not None and (value >= hi if hi_open else value > hi):
            raise ParameterError(name, value, f"must be {'<' if hi_open else '<='} {hi:g} {unit}".rstrip())

    check.bounds = (lo, hi, lo_open, hi_open)
    return check


def smallest_above(x: float) -> float:
    """The smallest double above ``x`` that tools read back safely: the next double, or above
    0 the smallest *normal* one (a subnormal min such as 5e-324 fails some XML readers)."""
    return sys.float_info.min if x == 0.0 else math.nextafter(x, math.inf)


class Slave(Fmi2Slave):
    """Base class of the project's facades. Subclasses implement :meth:`make_core` and
    :meth:`step` and declare their variables in ``__init__``."""

    #: the system's run (10 s at 10 ms) for a tool that runs one FMU alone
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
    #: what a state may hold in the attributes that are None at times (the codec checks a plain
    #: value against the instance's own, which None does not bound); subclasses add theirs
    STATE_KINDS: dict = {"failed": (type(None), str)}
    author = "takeover-cosim"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._meta: dict[str, _Meta] = {}
        # every Real variable's value, by value reference, and last the input generation
        # (counts the sets of inputs; a getter may cache what it computed from the inputs)
        self._fmi_values = np.zeros(1)
        self._fmi_view = memoryview(self._fmi_values)
        self._fmi_computed: list = []  # (value reference, getter) of the computed Real outputs
        self.core = None
        self.failed: Optional[str] = None  # why initialization failed, if it did
        # parameters whose set was refused: initialization fails while any remain, so a
        # host that ignores the refusal cannot silently run with the previous value
        self.rejected: dict[str, ParameterError] = {}

    # ----------------------------------------------------------------- declarations
    def parameter(self, name: str, start, unit: Optional[str], description: str, *,
                  check: Optional[Check] = None, min=None, max=None, min_open: bool = False,
                  kind: str = "Real",
                  variability: Fmi2Variability = Fmi2Variability.fixed) -> None:
        """A fixed parameter (set before initialization ends), validated by ``check``. A
        ``check_range`` check gives the advertised min/max; an open bound (``min_open``, or the
        check's) advertises the smallest accepted value above it (:func:`smallest_above`): a
        value that must be > 0 does not advertise min 0."""
        if getattr(check, "bounds", None) is not None and min is None and max is None:
            lo, hi, lo_open, hi_open = check.bounds
            min, min_open = lo, lo_open
            max = None if hi is None else -smallest_above(-hi) if hi_open else hi
        if min is not None and min_open:
            min = smallest_above(min)
        if kind == "Real":
            self._real_slot(name)
        setattr(self, name, start)
        var_type = {"Real": Real, "Integer": Integer, "String": String}[kind]
        self._meta[name] = _Meta(unit, min, max, (), check, kind)
        self.register_variable(var_type(name, causality=Fmi2Causality.parameter,
                                        variability=variability, initial=Fmi2Initial.exact,
                                        start=start, description=description))

    def input(self, name: str, start: float, unit: Optional[str], description: str) -> None:
        """A continuous Real input; its value is checked when a step uses it."""
        self._real_slot(name)
        setattr(self, name, float(start))
        self._meta[name] = _Meta(unit)
        self.register_variable(Real(name, causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    start=float(start), description=description))

    def output(self, name: str, unit: Optional[str], description: str, *,
               depends_on: Iterable[str] = (), getter=None) -> None:
        """A continuous Real output; ``depends_on`` lists the inputs it depends on directly."""
        if getter is None:
            self._real_slot(name)
            setattr(self, name, 0.0)
        else:
            getter = self._guarded(name, getter)
        self._meta[name] = _Meta(unit, depends_on=depends_on)
        self.register_variable(Real(name, causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.calculated, description=description,
                                    getter=getter))

    def _real_slot(self, name: str) -> None:
        """Make the attribute ``name`` of the Real variable about to be registered a view of
        its slot (its value reference) in the value buffer."""
        index, cls = len(self.vars), type(self)
        slots = cls.__dict__.get("_fmi_slots")
        if slots is None:
            slots = {}
            setattr(cls, "_fmi_slots", slots)
        if slots.get(name) != index:
            if name in slots or hasattr(cls, name):
                raise TypeError(f"{cls.__name__}: the variable {name} clashes with an attribute of the class")
            slots[name] = index
            setattr(cls, name, _value_property(name, index))
        if index + 2 > len(self._fmi_values):
            values = np.zeros(index + 2)
            values[:len(self._fmi_values) - 1] = self._fmi_values[:-1]
            self._fmi_values, self._fmi_view = values, memoryview(values)

    @classmethod
    def slot_range(cls, names: tuple) -> tuple[int, int]:
        """``(lo, hi)``: the value buffer's slots ``lo:hi`` of the Real variables ``names``,
        declared consecutively (as in one loop); TypeError if they are not. A facade's per-step
        path reads it once, through a :class:`SlotRange` class attribute."""
        index = [cls.__dict__["_fmi_slots"][n] for n in names]
        if index != list(range(index[0], index[0] + len(index))):
            raise TypeError(f"{cls.__name__}: the variables {names} are not declared consecutively")
        return index[0], index[-1] + 1

    @property
    def input_generation(self) -> float:
        """Counts the sets of inputs (by the native library or :meth:`_fmi_set_reals`): a
        getter may cache a value computed from the inputs while it is unchanged."""
        return self._fmi_view[-1]

    def _guarded(self, name: str, getter):
        """``getter`` such that an exception is logged as an error naming the output (the
        front turns the call into fmi2Error) and NaN is returned: an exception raised into
        pythonfmu's C layer would be fmi2Fatal and destroy the instance."""

        def guarded():
            try:
                return getter()
            except Exception as e:
                self._error(f"output {name} is undefined: {type(e).__name__}: {e}")
                return math.nan

        guarded.__qualname__ = guarded.__name__ = f"guarded<{name}>"
        return guarded

    # ------------------------------------------------------------ to be overridden
    def make_core(self):
        """Build the plain core from the parameters; raise ParameterError on bad ones."""
        raise NotImplementedError

    def step(self, t: float, h: float) -> None:
        """Advance the core over ``[t, t + h]``; raise ParameterError on bad inputs."""
        raise NotImplementedError

    def publish(self) -> None:
        """Copy the core's outputs to the output attributes (after init and every step)."""

    # --------------------------------------------------------------- FMI callbacks
    def _error(self, message: str) -> None:
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)

    def _check_parameters(self) -> None:
        for error in self.rejected.values():
            raise error
        for name, meta in self._meta.items():
            if meta.check is not None:
                meta.check(name, getattr(self, name))

    def exit_initialization_mode(self):
        try:
            self._check_parameters()
            self.core = self.make_core()
            self.publish()
            self.failed = None
        except ParameterError as e:
            self.failed = str(e)
            self._error(f"initialization failed: {e}")
        except Exception as e:  # a bug or an unexpected failure of the core: still no crash
            self.failed = f"{type(e).__name__}: {e}"
            self._error(f"initialization failed: {self.failed}\n{traceback.format_exc(limit=4)}")

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.core is None:
            self._error("doStep refused: " + (f"initialization failed ({self.failed})" if self.failed
                                               else "the FMU was not initialized"))
            return False
        # one rule for every FMU: a finite time and a finite step size > 0 (FMI 2.0: h > 0)
        if not (math.isfinite(current_time) and math.isfinite(step_size) and step_size > 0.0):
            what, value = (("currentCommunicationPoint", current_time) if not math.isfinite(current_time)
                           else ("communicationStepSize", step_size))
            self._error(f"doStep refused: {what} = {value!r} is invalid: must be a finite number"
                        f"{' > 0 s' if what == 'communicationStepSize' else ''}; the state is unchanged")
            return False
        # Cores are transactional: they check their inputs and their new state before
        # committing it, so a step that raises leaves the state as it was.
        try:
            self.step(current_time, step_size)
            self.publish()
            return True
        except ParameterError as e:
            self._error(f"doStep at t = {current_time:.6g} s failed: {e}; the state is unchanged")
        except Exception as e:
            self._error(f"doStep at t = {current_time:.6g} s failed: {type(e).__name__}: {e}\n"
                        f"{traceback.format_exc(limit=4)}")
        return False

    # ------------------------------------------------- the native library's entry points
    # build/native/fmi2_front.c looks these up once per instance. It checks value references,
    # types, array lengths and the call sequence before calling them, moves the Real inputs and
    # every stored Real value between the host's arrays and _fmi_values itself, and calls
    # Python only for what needs it: parameters (checked), computed outputs, other types.
    def _fmi_bridge(self) -> tuple:
        """``(address, count, kinds, names, values)``: the address of the value buffer (count
        Real slots by value reference, then the input generation), one kind byte per value
        reference (``KIND_*``), the variable names ('\\n'-separated, UTF-8) for messages, and
        the buffer itself (the library holds a reference so the address stays valid)."""
        n = len(self.vars)
        if len(self._fmi_values) != n + 1:
            values = np.zeros(n + 1)
            m = min(n, len(self._fmi_values) - 1)
            values[:m] = self._fmi_values[:m]
            self._fmi_values, self._fmi_view = values, memoryview(values)
        slots = type(self).__dict__.get("_fmi_slots", {})
        kinds, computed = bytearray(n), []
        for vr, var in self.vars.items():
            fixed = KIND_FIXED if (var.causality == Fmi2Causality.parameter and
                                   var.variability in (Fmi2Variability.fixed, Fmi2Variability.constant)) else 0
            if isinstance(var, Real):
                if var.causality == Fmi2Causality.input:
                    kind = KIND_REAL_INPUT
                elif var.causality == Fmi2Causality.parameter:
                    kind = KIND_REAL_PARAMETER
                elif slots.get(var.name) == vr:
                    kind = KIND_REAL_STORED
                else:
                    kind, _ = KIND_REAL_COMPUTED, computed.append((vr, var.getter))
            else:
                kind = {Integer: KIND_INTEGER, String: KIND_STRING}.get(type(var), KIND_BOOLEAN)
            kinds[vr] = kind | fixed
        self._fmi_computed = computed
        names = "\n".join(v.name for v in self.vars.values()).encode()
        return (self._fmi_values.__array_interface__["data"][0], n, bytes(kinds), names, self._fmi_values)

    #: A facade may define ``computed_outputs()``: the values of all its computed Real outputs,
    #: in the order they were declared, from one evaluation. The native library's refresh then
    #: makes one Python call for them all instead of one getter call per output (the getters
    #: stay, for any other caller). An exception in it is logged as an error naming the outputs,
    #: which are NaN, as a getter's would be (see :meth:`_guarded`).
    computed_outputs: Optional[Callable[[], tuple]] = None

    def _fmi_refresh(self) -> None:
        """Evaluate the computed Real outputs into the value buffer (before fmi2GetReal reads it)."""
        view, compute = self._fmi_view, self.computed_outputs
        if compute is None:
            for vr, getter in self._fmi_computed:
                view[vr] = getter()
            return
        try:
            values = compute()
        except Exception as e:
            names = [self.vars[vr].name for vr, _ in self._fmi_computed]
            self._error(f"output{'s' * (len(names) > 1)} {', '.join(names)} "
                        f"{'are' if len(names) > 1 else 'is'} undefined: {type(e).__name__}: {e}")
            values = (math.nan,) * len(self._fmi_computed)
        for (vr, _), value in zip(self._fmi_computed, values):
            view[vr] = value

    # The arrays come as memoryviews of bytes over the host's C arrays (valid during the call
    # only): value references are unsigned int ("I"), Integers and Booleans int ("i").
    def _fmi_set_reals(self, vrs, values) -> None:
        """fmi2SetReal of parameters (and inputs with them)."""
        self._set(vrs.cast("I"), values.cast("d"), Real)
        self._fmi_view[-1] += 1.0

    def _fmi_set_ints(self, vrs, values) -> None:
        self._set(vrs.cast("I"), values.cast("i"), Integer)

    def _fmi_set_bools(self, vrs, values) -> None:
        self._set(vrs.cast("I"), [v != 0 for v in values.cast("i")], Boolean)

    def _fmi_set_strings(self, vrs, values: list) -> None:
        self._set(vrs.cast("I"), values, String)

    def _fmi_get_ints(self, vrs, out) -> None:
        out = out.cast("i")
        for i, vr in enumerate(vrs.cast("I")):
            out[i] = int(self.vars[vr].getter())

    def _fmi_get_bools(self, vrs, out) -> None:
        out = out.cast("i")
        for i, vr in enumerate(vrs.cast("I")):
            out[i] = 1 if self.vars[vr].getter() else 0

    def _fmi_get_strings(self, vrs) -> list:
        return [str(self.vars[vr].getter()) for vr in vrs.cast("I")]

    def set_integer(self, vrs, values):
        self._set(vrs, values, Integer)

    def set_string(self, vrs, values):
        self._set(vrs, values, String)

    def _set(self, vrs, values, var_type) -> None:
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if not isinstance(var, var_type):
                what = (f"value reference {vr} is {var.name}, a {type(var).__name__} {var.causality.name}"
                        if var is not None else f"value reference {vr} is no variable of this FMU")
                self._error(f"set{var_type.__name__} refused: {what}, not a {var_type.__name__} "
                            f"(value {value!r} not set); the value is unchanged")
                continue
            meta = self._meta.get(var.name)
            if var.causality == Fmi2Causality.parameter and meta is not None and meta.check is not None:
                try:
                    meta.check(var.name, value)
                except ParameterError as e:
                    self.rejected[var.name] = e
                    self._error(f"set{var_type.__name__} refused: {e}; the value is unchanged")
                    continue
                self.rejected.pop(var.name, None)
            if var.setter is None:
                self._error(f"set{var_type.__name__} refused: {var.name} cannot be set")
                continue
            var.setter(value)

    # ------------------------------------------------------------------ FMU state
    # The front calls these from fmi2GetFMUstate / fmi2SetFMUstate / fmi2(De)SerializeFMUstate.
    # An exception here would reach the host as a traceback: expected failures are logged as
    # one-line errors instead (the front returns fmi2Error) and the instance is unchanged.
    def _state_owner(self) -> tuple:
        return (type(self).__name__, STATE_FORMAT)

    def _snapshot(self) -> dict:
        # one deepcopy of the whole dict: references shared between attributes stay shared
        state = copy.deepcopy({k: v for k, v in self.__dict__.items() if k not in _NOT_STATE})
        state[_STATE_OWNER] = self._state_owner()
        return state

    def _restore(self, state: dict) -> None:
        if not isinstance(state, dict) or state.get(_STATE_OWNER) != self._state_owner():
            owner = state.get(_STATE_OWNER) if isinstance(state, dict) else type(state).__name__
            self._error(f"fmi2SetFMUstate refused: the state belongs to {owner!r}, not to "
                        f"{self._state_owner()!r}; the instance is unchanged")
            return
        new = copy.deepcopy(state)  # the same state may be set again later
        del new[_STATE_OWNER]
        values = new.pop("_fmi_values")
        for k in [k for k in self.__dict__ if k not in _NOT_STATE and k not in new and k != "_fmi_values"]:
            delattr(self, k)  # created after the state was taken
        self.__dict__.update(new)
        # in place: the native library holds the buffer's address
        self._fmi_values[:] = values

    def _get_fmu_state(self) -> dict:
        return self._snapshot()

    def _set_fmu_state(self, state) -> None:
        self._restore(state)

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        """The bytes of a state (:mod:`.state_codec`: plain values and numeric arrays, no code)."""
        owner = state.get(_STATE_OWNER, ("?",))[0]
        return state_codec.encode(str(owner), {k: v for k, v in state.items() if k != _STATE_OWNER})

    def _fmu_state_from_bytes(self, data) -> Optional[dict]:
        """The state of ``data``, parsed and checked against this FMU's layout here, at
        fmi2DeSerializeFMUstate: a state as :meth:`_get_fmu_state` makes it (so that
        fmi2SetFMUstate of it cannot fail), or None after logging why the bytes are refused
        (the front then returns fmi2Error and no state). The instance is unchanged either way."""
        try:
            return self._state_from_decoded(state_codec.decode(data))
        except (state_codec.StateError, ParameterError) as e:
            why = str(e)
        except Exception as e:  # make_core failed on the state's parameters, or a bug: no traceback
            why = f"{type(e).__name__}: {e}"
        self._error(f"fmi2DeSerializeFMUstate refused: the bytes are not a state of this "
                    f"{type(self).__name__}: {why.splitlines()[0] if why else '?'}; the instance is unchanged")
        return None

    def _twin(self) -> "Slave":
        """A private copy of this instance to build a state on: the FMI plumbing and the
        identity shared (the log queue too), the state deep-copied, its own value buffer."""
        twin = object.__new__(type(self))
        twin.__dict__.update({k: v for k, v in self.__dict__.items() if k in _NOT_STATE})
        twin.__dict__.update(copy.deepcopy({k: v for k, v in self.__dict__.items() if k not in _NOT_STATE}))
        twin._fmi_view = memoryview(twin._fmi_values)
        return twin

    def _state_from_decoded(self, decoded: "state_codec.Decoded") -> dict:
        """The state of ``decoded``, checked against this FMU's own layout on a twin of the
        instance: the parameters are checked as a setter would, the core is rebuilt from them
        by ``make_core`` and the state's values are written into that fresh core (objects are
        never created from the bytes). Raises StateError or ParameterError on any mismatch."""
        if decoded.owner != type(self).__name__:
            raise state_codec.StateError(f"the state belongs to {decoded.owner[:60]!r}, not to "
                                         f"{type(self).__name__!r}")
        tree = decoded.tree
        if _NOT_STATE & set(tree):
            raise state_codec.StateError(f"attributes {sorted(_NOT_STATE & set(tree))} are not state")
        twin = self._twin()
        # the plain values first (the value buffer of the Reals, the other parameters): the core
        # is built from the parameters they hold
        for k, node in tree.items():
            if isinstance(node, (type(None), bool, int, float, str)) or \
                    (isinstance(node, dict) and set(node) <= {"array", "scalar", "value"}):
                if k in twin.__dict__ and not state_codec.is_object(twin.__dict__[k]):
                    setattr(twin, k, state_codec.apply(twin.__dict__[k], node, decoded, k, []))
        if len(twin._fmi_values) != len(self._fmi_values):
            raise state_codec.StateError(f"_fmi_values: {len(twin._fmi_values)} values where this FMU "
                                         f"has {len(self._fmi_values)}")
        twin._fmi_view = memoryview(twin._fmi_values)
        for name, meta in self._meta.items():
            var = next((v for v in self.vars.values() if v.name == name), None)
            if var is None or var.causality != Fmi2Causality.parameter:
                continue
            value = getattr(twin, name)
            want = {"Real": (int, float), "Integer": (int,), "String": (str,), "Boolean": (bool,)}.get(meta.kind, ())
            if (isinstance(value, bool) != (meta.kind == "Boolean")) or not isinstance(value, want):
                raise state_codec.StateError(f"parameter {name}: {str(value)[:40]!r} is no {meta.kind}")
            if meta.check is not None:
                meta.check(name, value)
        if isinstance(tree.get("core"), dict) and "object" in tree["core"]:
            twin.core = twin.make_core()
        own = {k: v for k, v in twin.__dict__.items() if k not in _NOT_STATE}
        unknown = set(tree) - set(own)
        if unknown:
            raise state_codec.StateError(f"attributes {sorted(map(str, unknown))[:6]} are not this FMU's")
        new, dropped = state_codec.apply_fields(own, tree, decoded, "", [])
        for k in dropped:
            delattr(twin, k)
        twin.__dict__.update(new)
        state = {k: v for k, v in twin.__dict__.items() if k not in _NOT_STATE}  # the twin's own
        kinds = {k: v for cls in reversed(type(self).__mro__) for k, v in vars(cls).get("STATE_KINDS", {}).items()}
        for name, allowed in kinds.items():
            value = state.get(name)
            if name in state and (not isinstance(value, allowed) or (type(value) is bool and bool not in allowed)):
                raise state_codec.StateError(f"{name}: a {type(value).__name__} where this FMU holds "
                                             f"{' or '.join(k.__name__ for k in allowed)}")
        state[_STATE_OWNER] = self._state_owner()
        return state

    # ------------------------------------------------------------ model description
    def to_xml(self, model_options: dict = dict()) -> Element:
        root = super().to_xml(model_options)
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        units = set()
        for node in root.find("ModelVariables"):
            meta = self._meta.get(node.get("name"))
            if meta is None:
                continue
            typed = node[0]
            if meta.unit:
                typed.set("unit", meta.unit)
                units.add(meta.unit)
            if meta.min is not None:  # (repr: the shortest text that reads back the same number)
                typed.set("min", repr(meta.min))
            if meta.max is not None:
                typed.set("max", repr(meta.max))
        # UnitDefinitions go right after the CoSimulation element (schema order).
        if units:
            root.insert(list(root).index(root.find("CoSimulation")) + 1, unit_definitions_xml(sorted(units)))
        # ModelStructure: outputs with their direct dependencies, and the initial unknowns.
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [v for v in self.vars.values() if v.causality == Fmi2Causality.output]
        if outputs:
            out_node = SubElement(structure, "Outputs")
            init_node = SubElement(structure, "InitialUnknowns")
            for v in outputs:
                deps = " ".join(str(index[d]) for d in self._meta[v.name].depends_on)
                SubElement(out_node, "Unknown", index=str(index[v.name]), dependencies=deps)
            for v in outputs:
                # at initialization an output may depend on its direct inputs and on parameters
                knowns = [index[d] for d in self._meta[v.name].depends_on]
                knowns += [index[p.name] for p in self.vars.values() if p.causality == Fmi2Causality.parameter]
                SubElement(init_node, "Unknown", index=str(index[v.name]),
                           dependencies=" ".join(map(str, sorted(knowns))))
        return root
