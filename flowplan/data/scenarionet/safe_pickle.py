"""A restricted unpickler for ScenarioNet files: data only, never code.

``pickle.load`` on an untrusted file can call any importable function (a
``__reduce__`` payload that runs ``os.system`` is three opcodes). Real
ScenarioNet pickles need only numpy's array reconstruction, a few builtin
containers and ``_codecs.encode`` (protocol 2 bytes), so :func:`load` resolves
exactly those globals itself, from a fixed table, and refuses every other
one *before* anything is imported or called. The list follows
``docs/datasets.md``, "ScenarioNet" (facts from the two real files and the public
ScenarioNet/MetaDrive writers).
"""

from __future__ import annotations

import _codecs
import collections
import io
import pickle

import numpy as np

from flowplan.core.errors import RecordError


def _numpy_globals() -> dict[tuple[str, str], object]:
    core = np._core if hasattr(np, "_core") else np.core  # numpy >= 2 keeps numpy.core as a shim
    reconstruct = core.multiarray._reconstruct
    scalar = core.multiarray.scalar
    frombuffer = core.numeric._frombuffer
    table = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for mod in ("numpy.core", "numpy._core"):  # files written by numpy 1.x and 2.x
        table[(f"{mod}.multiarray", "_reconstruct")] = reconstruct
        table[(f"{mod}.multiarray", "scalar")] = scalar
        table[(f"{mod}.numeric", "_frombuffer")] = frombuffer
    return table


#: (module, name) -> the object a ScenarioNet pickle may reference. Nothing else.
ALLOWED_GLOBALS: dict[tuple[str, str], object] = {
    **_numpy_globals(),
    ("collections", "defaultdict"): collections.defaultdict,
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("builtins", "int"): int,
    ("builtins", "float"): float,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("_codecs", "encode"): _codecs.encode,
}
# protocol 0-2 pickles written by Python 3 name the builtins as Python 2 did
ALLOWED_GLOBALS.update({("__builtin__", "long" if n == "int" else n): v
                        for (m, n), v in list(ALLOWED_GLOBALS.items()) if m == "builtins"})
ALLOWED_GLOBALS[("__builtin__", "int")] = int


class RefusedGlobal(pickle.UnpicklingError):
    """The pickle references a global outside :data:`ALLOWED_GLOBALS`."""


class _Restricted(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        try:
            return ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise RefusedGlobal(f"{module}.{name}") from None

    def persistent_load(self, pid):
        raise pickle.UnpicklingError("persistent ids are not allowed")


def loads(data: bytes, source: str = "<bytes>"):
    """Unpickle ``data`` with the restricted table; errors are :class:`RecordError`
    naming ``source`` (kinds ``refused_global``, ``truncated``, ``not_pickle``)."""
    try:
        return _Restricted(io.BytesIO(data)).load()
    except RefusedGlobal as e:
        raise RecordError(source, None, "refused_global",
                          f"refused to load: the pickle references {e}, which a ScenarioNet file never needs "
                          "(it could run code)") from None
    except EOFError:
        raise RecordError(source, None, "truncated", "truncated pickle (ends before its STOP opcode)") from None
    except (pickle.UnpicklingError, ValueError, TypeError, KeyError, IndexError, AttributeError,
            OverflowError, MemoryError, UnicodeDecodeError, ImportError) as e:
        kind = "truncated" if "truncated" in str(e) or "ran out of input" in str(e).lower() else "not_pickle"
        raise RecordError(source, None, kind, f"not a readable pickle ({type(e).__name__}: {e})") from None


def load(path) -> object:
    """Read and unpickle one file with the restricted table."""
    with open(path, "rb") as f:
        return loads(f.read(), str(path))
