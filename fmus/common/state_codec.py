"""FMU state bytes that are data, never code: the encoding behind ``fmi2SerializeFMUstate``.

An FMU state is something a host stores and may load from anywhere, so its bytes must not be
able to construct objects or run code (pickle can do both). The bytes are

    MAGIC (16 bytes) | format (uint32 LE) | header length n (uint32 LE) | header (n bytes, JSON) | arrays

The JSON header holds the FMU class name, the format and a tree of plain values: ``null``,
booleans, integers, floats (``NaN``/``Infinity`` as Python's json writes them), strings,
``{"list": [...]}``, ``{"tuple": [...]}``, ``{"dict": [[key, value], ...]}``, numpy arrays as
``{"array": i}`` (dtype, shape and byte range of array ``i`` in ``"arrays"``; the raw
little-endian data follows the header) and numpy scalars as ``{"scalar": dtype, "value": x}``.
Objects are written as ``{"object": class name, "fields": {...}}``, a second reference to one
object as ``{"same": i}`` and a function or method as ``{"callable": name}``; a refused
parameter (:class:`ParameterError`) as its four plain fields.

Decoding (:func:`decode`) only parses and bounds the bytes; nothing is looked up by name.
The tree is then *applied* onto this FMU's own layout (:func:`apply`): every object of the
state must be met, at the same place, by an object of the same class in a template the FMU
built itself from the state's parameters (``make_core``), with exactly the same fields; an
array must keep its dtype and trailing dimensions; a callable must meet a callable. Anything else is a
:class:`StateError` naming the place, and the instance is left unchanged.
"""
from __future__ import annotations

import json
import math
import struct
import types
from typing import Any

import numpy as np

from .errors import ParameterError

MAGIC = b"takeover-state\x00\x01"
#: version of this encoding; bump when the tree's grammar changes
FORMAT = 2
#: dtypes an array may have (little-endian numbers and booleans only: no objects, no strings)
DTYPES = frozenset({"<f8", "<f4", "<i8", "<i4", "|b1", "<c16", "<u8", "<u4", "|u1", "|i1"})
#: the largest state we decode [bytes] (the biggest real one is well under 1 MB)
MAX_BYTES = 64 * 2 ** 20
_HEAD = struct.Struct("<16sII")
_PLAIN = (type(None), bool, int, float, str)
_SKIP_SLOTS = frozenset({"__weakref__", "__dict__"})
_FUNCTIONS = (types.FunctionType, types.MethodType, types.BuiltinFunctionType, type)


class StateError(ValueError):
    """Bytes that are not a state of this FMU, or a state that does not fit its layout."""


# ------------------------------------------------------------------------------ encoding
def _fields(obj) -> dict[str, Any]:
    out = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if name not in _SKIP_SLOTS and name not in out and hasattr(obj, name):
                out[name] = getattr(obj, name)
    return out


def encode(owner: str, state: dict) -> bytes:
    """The bytes of ``state`` (a dict of attribute -> value) of the FMU class ``owner``."""
    arrays: list[np.ndarray] = []
    seen: dict[int, int] = {}
    keep: list = []  # the objects met, alive while ids are compared

    def node(x):
        if isinstance(x, float):
            return x
        if isinstance(x, _PLAIN):
            return x
        if isinstance(x, np.ndarray):
            if x.dtype.str not in DTYPES:
                raise StateError(f"array of dtype {x.dtype} cannot be serialised")
            arrays.append(np.ascontiguousarray(x))
            return {"array": len(arrays) - 1}
        if isinstance(x, np.generic):
            if x.dtype.str not in DTYPES:
                raise StateError(f"scalar of dtype {x.dtype} cannot be serialised")
            return {"scalar": x.dtype.str, "value": x.item() if x.dtype.kind != "c" else [x.real, x.imag]}
        if isinstance(x, ParameterError):
            return {"parameter_error": [node(x.name), node(x.value), node(x.reason), node(x.kind)]}
        if isinstance(x, _FUNCTIONS):
            return {"callable": getattr(x, "__qualname__", type(x).__name__)}
        if id(x) in seen:
            return {"same": seen[id(x)]}
        seen[id(x)] = len(seen)
        keep.append(x)
        if isinstance(x, list):
            return {"list": [node(v) for v in x]}
        if isinstance(x, tuple):
            return {"tuple": [node(v) for v in x]}
        if isinstance(x, dict):
            return {"dict": [[node(k), node(v)] for k, v in x.items()]}
        return {"object": type(x).__qualname__, "fields": {k: node(v) for k, v in _fields(x).items()}}

    tree = {k: node(v) for k, v in state.items()}
    table, offset = [], 0
    for a in arrays:
        table.append([a.dtype.str, list(a.shape), offset, a.nbytes])
        offset += a.nbytes
    header = json.dumps({"fmu": owner, "format": FORMAT, "arrays": table, "state": tree},
                        separators=(",", ":")).encode()
    return b"".join([_HEAD.pack(MAGIC, FORMAT, len(header)), header] + [a.tobytes() for a in arrays])


# ------------------------------------------------------------------------------ decoding
class Decoded:
    """A parsed state: the owner's class name, the tree and its arrays (nothing applied yet)."""

    def __init__(self, owner: str, tree: dict, arrays: list[np.ndarray]):
        self.owner, self.tree, self.arrays = owner, tree, arrays


def decode(data: bytes) -> Decoded:
    """Parse and bound ``data``; :class:`StateError` (one line) if it is not such bytes."""
    data = bytes(data)
    if len(data) > MAX_BYTES:
        raise StateError(f"{len(data)} bytes: larger than any state ({MAX_BYTES} bytes)")
    if len(data) < _HEAD.size:
        raise StateError(f"{len(data)} bytes: too short for a state")
    magic, fmt, n = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise StateError("not a takeover-cosim FMU state (wrong magic)")
    if fmt != FORMAT:
        raise StateError(f"state format {fmt}, this FMU reads format {FORMAT}")
    if n > len(data) - _HEAD.size:
        raise StateError(f"header of {n} bytes runs past the end ({len(data)} bytes)")
    try:
        head = json.loads(data[_HEAD.size:_HEAD.size + n].decode("utf-8"))
    except (ValueError, RecursionError) as e:
        raise StateError(f"unreadable header ({type(e).__name__})") from None
    if not isinstance(head, dict) or set(head) != {"fmu", "format", "arrays", "state"}:
        raise StateError("header is not {fmu, format, arrays, state}")
    if head["format"] != FORMAT or not isinstance(head["fmu"], str) or not isinstance(head["state"], dict) \
            or not isinstance(head["arrays"], list):
        raise StateError("header fields of the wrong type")
    blob = memoryview(data)[_HEAD.size + n:]
    arrays, end = [], 0
    for i, entry in enumerate(head["arrays"]):
        if not (isinstance(entry, list) and len(entry) == 4 and entry[0] in DTYPES
                and isinstance(entry[1], list) and all(type(d) is int and 0 <= d <= len(blob) for d in entry[1])
                and all(type(v) is int for v in entry[2:])):
            raise StateError(f"array {i}: malformed entry")
        dtype, shape, offset, nbytes = np.dtype(entry[0]), tuple(entry[1]), entry[2], entry[3]
        if len(shape) > 8 or offset != end or nbytes != math.prod(shape) * dtype.itemsize \
                or offset + nbytes > len(blob):
            raise StateError(f"array {i}: shape {shape} and byte range do not fit the data")
        arrays.append(np.frombuffer(blob[offset:offset + nbytes], dtype=dtype).reshape(shape).copy())
        end = offset + nbytes
    if end != len(blob):
        raise StateError(f"{len(blob) - end} bytes after the last array")
    return Decoded(head["fmu"], head["state"], arrays)


# ------------------------------------------------------------------------------ applying
def is_object(x) -> bool:
    """Whether ``x`` is an object a state may fill but never create (not plain data, not a function)."""
    return not isinstance(x, _PLAIN + (np.ndarray, np.generic, list, tuple, dict, ParameterError) + _FUNCTIONS)


def _kind(x: Any) -> str:
    """A plain value's kind as a state may change it: a text, a truth value or a number (an int
    and a float alike); "" for None and anything else."""
    if isinstance(x, str):
        return "text"
    if isinstance(x, (bool, np.bool_)):
        return "truth"
    if isinstance(x, (int, float, np.integer, np.floating)):
        return "number"
    return ""


def apply(template: Any, node: Any, decoded: Decoded, where: str, objects: list) -> Any:
    """The value of ``node`` at ``where``, built onto ``template`` (this FMU's own value there).

    Objects are never created: an object node fills the fields of the template's object of
    the same class (in place: the caller passes a private copy of its template)."""
    if isinstance(template, np.ndarray) and not (isinstance(node, dict) and set(node) == {"array"}):
        raise StateError(f"{where}: this FMU has an array {template.dtype}{list(template.shape)} there")
    if isinstance(node, _PLAIN):
        if is_object(template):
            raise StateError(f"{where}: a plain value where this FMU has a {type(template).__name__}")
        if _kind(template) and _kind(node) and _kind(template) != _kind(node):  # None: either is fine
            raise StateError(f"{where}: a {type(node).__name__} where this FMU has a {type(template).__name__}")
        return node
    if isinstance(node, list) or not isinstance(node, dict) or len(node) == 0:
        raise StateError(f"{where}: malformed value")
    kind = next(iter(node))
    if kind == "array" and set(node) == {"array"}:
        i = node["array"]
        if type(i) is not int or not 0 <= i < len(decoded.arrays):
            raise StateError(f"{where}: no array {i!r}")
        a = decoded.arrays[i]
        # the dtype and the trailing dimensions are the layout; the length may be state (a
        # history that grows)
        if isinstance(template, np.ndarray) and (template.dtype != a.dtype or template.ndim != a.ndim
                                                 or template.shape[1:] != a.shape[1:]):
            raise StateError(f"{where}: array {a.dtype}{list(a.shape)} where this FMU has "
                             f"{template.dtype}{list(template.shape)}")
        if is_object(template):
            raise StateError(f"{where}: an array where this FMU has a {type(template).__name__}")
        if isinstance(template, np.ndarray) and template.flags.writeable and template.shape == a.shape:
            template[...] = a  # in place: views of the array (an FMU's value buffer) stay valid
            return template
        return a.copy()
    if kind == "scalar" and set(node) == {"scalar", "value"}:
        if node["scalar"] not in DTYPES or not isinstance(node["value"], (bool, int, float, list)):
            raise StateError(f"{where}: malformed scalar")
        value = complex(*node["value"]) if isinstance(node["value"], list) and len(node["value"]) == 2 \
            else node["value"]
        try:
            return np.array(value, dtype=np.dtype(node["scalar"]))[()]
        except (TypeError, ValueError, OverflowError):
            raise StateError(f"{where}: malformed scalar") from None
    if kind == "parameter_error" and set(node) == {"parameter_error"}:
        args = node["parameter_error"]
        if not (isinstance(args, list) and len(args) == 4 and all(isinstance(a, str) for a in (args[0], args[2], args[3]))
                and isinstance(args[1], (type(None), bool, int, float, str))):
            raise StateError(f"{where}: malformed refused parameter")
        return ParameterError(*args)
    if kind == "callable" and set(node) == {"callable"}:
        if not isinstance(template, _FUNCTIONS):
            raise StateError(f"{where}: a function where this FMU has {type(template).__name__}")
        return template
    if kind == "same" and set(node) == {"same"}:
        i = node["same"]
        if type(i) is not int or not 0 <= i < len(objects):
            raise StateError(f"{where}: reference to an unknown value {i!r}")
        return objects[i]
    if kind in ("list", "tuple") and set(node) == {kind} and isinstance(node[kind], list):
        items = node[kind]
        slot = len(objects)
        objects.append(None)
        same = isinstance(template, (list, tuple)) and len(template) == len(items)
        out = [apply(template[i] if same else None, v, decoded, f"{where}[{i}]", objects)
               for i, v in enumerate(items)]
        objects[slot] = out if kind == "list" else tuple(out)
        return objects[slot]
    if kind == "dict" and set(node) == {"dict"} and isinstance(node["dict"], list):
        slot = len(objects)
        out: dict = {}
        objects.append(out)
        for pair in node["dict"]:
            if not (isinstance(pair, list) and len(pair) == 2):
                raise StateError(f"{where}: malformed dict entry")
            key = apply(None, pair[0], decoded, f"{where} (a key)", objects)
            try:
                hash(key)
            except TypeError:
                raise StateError(f"{where}: a key of type {type(key).__name__}") from None
            sub = template.get(key) if isinstance(template, dict) else None
            out[key] = apply(sub, pair[1], decoded, f"{where}[{key!r}]", objects)
        return out
    if kind == "object" and set(node) == {"object", "fields"} and isinstance(node["fields"], dict):
        if not is_object(template) or type(template).__qualname__ != node["object"]:
            raise StateError(f"{where}: a {str(node['object'])[:60]} where this FMU has "
                             f"{type(template).__name__ if template is not None else 'nothing'}")
        objects.append(template)
        values, dropped = apply_fields(_fields(template), node["fields"], decoded, where, objects)
        for name in dropped:
            object.__delattr__(template, name)
        for name, value in values.items():
            object.__setattr__(template, name, value)
        return template
    raise StateError(f"{where}: malformed value")


def apply_fields(have: dict, fields: dict, decoded: Decoded, where: str, objects: list) -> tuple[dict, list]:
    """The new values of an object's fields (``have``: the template's) from the state's
    ``fields``, and the template's fields the state does not have. Fields may come and go
    with how an object was made (a gain map computed or read from the cache), but only
    plain data: every object of the template must be in the state, and a field the template
    lacks cannot be an object. A function the template lacks is left out (functions serve
    the building of a core, which the state holds built)."""
    values = {}
    for name, sub in fields.items():
        if not isinstance(name, str) or not name.isidentifier() or name.startswith("__"):
            raise StateError(f"{where}: field name {str(name)[:40]!r} is not allowed")
        if name not in have and isinstance(sub, dict) and set(sub) == {"callable"}:
            continue
        values[name] = apply(have.get(name), sub, decoded, f"{where}.{name}" if where else name, objects)
    dropped = [name for name in have if name not in fields]
    for name in dropped:
        if is_object(have[name]):
            raise StateError(f"{where}.{name}: the state has no {type(have[name]).__name__} there")
    return values, dropped
