"""Reading pickled NumPy files without running code from them.

Some published datasets (6-DoF GraspNet's demo scenes) store a dict of arrays as a pickled object array
in a `.npy` file. `np.load(allow_pickle=True)` would let such a file call any function on load; this
reader unpickles with an allow-list instead: arrays, dtypes, and the containers and scalars pickle builds
without globals (dicts, lists, tuples, strings, bytes, numbers, booleans, None). Any other global is
refused with an `InputError` that names it.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from graspctl.errors import InputError

MAX_PICKLE_BYTES = 512 * 1024**2  # a pickled scene larger than this is refused before it is read

# (module, name) pairs a pickled ndarray needs; numpy moved `core` to `_core` in 2.0, and Python 2
# pickles name the old module, so both spellings are admitted.
_ALLOWED_GLOBALS = {
    (module, name)
    for module in ("numpy.core.multiarray", "numpy._core.multiarray")
    for name in ("_reconstruct", "scalar")
} | {
    ("numpy.core._multiarray_umath", "_reconstruct"),
    ("numpy._core._multiarray_umath", "_reconstruct"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list."""


class _ArrayUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED_GLOBALS:
            raise UnsafePickleError(f"refused to load {module}.{name}: only numpy arrays and plain data")
        if module.startswith("numpy.core."):  # numpy 2's name for it, without the deprecation warning
            module = "numpy._core." + module[len("numpy.core.") :]
        return super().find_class(module, name)


def load_arrays(stream: BinaryIO, encoding: str = "latin1") -> Any:
    """Unpickle plain data and numpy arrays from `stream`; anything else raises `UnsafePickleError`."""
    return _ArrayUnpickler(stream, encoding=encoding).load()


def load_object_npy(path: str | Path, encoding: str = "latin1") -> Any:
    """The object held by a `.npy` file whose array is a pickled object array (dtype `|O`).

    A 0-d object array gives its one element (the dict 6-DoF GraspNet stores); other shapes give the
    array itself. Raises `InputError` naming the file for a file that is not such a `.npy`, a pickle that
    asks for code, or one larger than `MAX_PICKLE_BYTES`.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_PICKLE_BYTES:
            raise InputError(path, f"pickled .npy of {size} bytes exceeds the {MAX_PICKLE_BYTES}-byte limit")
        with path.open("rb") as stream:
            version = np.lib.format.read_magic(stream)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(stream)
            elif version in ((2, 0), (3, 0)):
                shape, _, dtype = np.lib.format.read_array_header_2_0(stream)
            else:
                raise InputError(path, f"unsupported .npy version {version}")
            if dtype != np.dtype(object):
                raise InputError(path, f"expected a pickled object array, found dtype {dtype}")
            payload = stream.read()
        value = load_arrays(io.BytesIO(payload), encoding)
    except UnsafePickleError as err:
        raise InputError(path, str(err)) from None
    except InputError:
        raise
    except (OSError, ValueError, EOFError, pickle.UnpicklingError, TypeError, AttributeError) as err:
        raise InputError(path, f"not a readable pickled .npy ({type(err).__name__}: {err})") from None
    if not isinstance(value, np.ndarray) or value.dtype != object:
        raise InputError(path, "the pickle does not hold an object array")
    if value.shape != tuple(shape):
        raise InputError(path, f"the array's shape {value.shape} differs from the header's {tuple(shape)}")
    return value.item() if value.shape == () else value
