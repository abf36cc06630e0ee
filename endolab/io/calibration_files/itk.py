"""ITK transform files (``.tfm``, ``.txt``, ``.h5``), as 3D Slicer and SimpleITK read and write them.

Conventions, and exactly which matrix is written
------------------------------------------------
* ITK works in LPS coordinates, Slicer's scene in RAS; the two differ by ``F = diag(-1, -1, 1, 1)``
  (flip x and y), so a matrix ``A`` in RAS is ``F A F`` in LPS.
* ITK stores a transform in the *resampling* convention: it maps points from the fixed (output,
  parent) space to the moving (child) space. A Slicer transform node's "to parent" matrix (the
  *modelling* convention: child -> parent) is therefore the inverse of what the file holds, the
  "from parent" transform. Slicer inverts linear transforms as needed when it writes an ITK file
  (Slicer developer guide, "Transforms: Transform files",
  https://slicer.readthedocs.io/en/latest/developer_guide/modules/transforms.html), and its script
  repository converts a file's matrix with ``T_slicer = lps2ras @ inv(T_itk) @ ras2lps``.

endolab reads its frames as Slicer's RAS and a transform ``T_dst_src`` as a node whose parent is
``dst`` and whose child is ``src``. So the file holds::

    T_file = F @ inv(T_dst_src) @ F          (LPS, dst -> src: "from parent")

and loading it into Slicer shows ``T_dst_src`` as the node's "to parent" matrix, while
``SimpleITK.ReadTransform(file).TransformPoint(p)`` maps a point ``p`` given in dst's LPS coordinates
to src's LPS coordinates. The reader undoes this: ``T_dst_src = F @ inv(T_file) @ F``.

Text files are ``#Insight Transform File V1.0`` with one ``AffineTransform_double_3_3``
(``Parameters``: the 3x3 block row by row, then the translation; ``FixedParameters``: the centre,
0 0 0). The reader also takes the float and ``MatrixOffsetTransformBase`` variants and a non-zero
centre ``c`` (``x -> A (x - c) + t + c``). HDF5 files (ITK's ``/TransformGroup/0/TransformType``,
``TransformParameters``, ``TransformFixedParameters``) need ``h5py``.
"""

from __future__ import annotations

import io as _bytes_io
from pathlib import Path

import numpy as np

from ...errors import DataError, InputError
from ..provenance import write_bytes, write_text
from ._common import format_number, read_text

__all__ = [
    "EXTENSIONS",
    "HEADER",
    "F_RAS_LPS",
    "to_file_matrix",
    "from_file_matrix",
    "dumps_text",
    "loads_text",
    "is_itk_text",
    "write_h5",
    "read_h5",
    "write_text_file",
    "read_text_file",
]

EXTENSIONS = (".tfm", ".txt", ".h5", ".hdf5")
HEADER = "#Insight Transform File V1.0"
F_RAS_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
_TYPES = {
    f"{k}_{t}_3_3" for k in ("AffineTransform", "MatrixOffsetTransformBase") for t in ("double", "float")
}
_WRITE_TYPE = "AffineTransform_double_3_3"


def to_file_matrix(T_dst_src: np.ndarray) -> np.ndarray:
    """The matrix an ITK file holds for ``T_dst_src``: ``F @ inv(T_dst_src) @ F`` (LPS, dst -> src)."""
    return F_RAS_LPS @ np.linalg.inv(T_dst_src) @ F_RAS_LPS


def from_file_matrix(T_file: np.ndarray) -> np.ndarray:
    """``T_dst_src`` from an ITK file's matrix (the inverse of :func:`to_file_matrix`)."""
    T = F_RAS_LPS @ np.linalg.inv(T_file) @ F_RAS_LPS
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def is_itk_text(text: str) -> bool:
    """True when ``text`` starts like an ITK text transform file."""
    return text.lstrip().startswith("#Insight Transform File")


def _parameters(T_file: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([T_file[:3, :3].ravel(), T_file[:3, 3]]), np.zeros(3)


def _matrix(kind: str, params: np.ndarray, fixed: np.ndarray, path: Path) -> np.ndarray:
    if kind not in _TYPES:
        raise DataError(
            f"{path} holds an ITK {kind!r}, not a linear 3-D transform; endolab reads "
            f"{', '.join(sorted(_TYPES))} (save the transform as a linear transform)"
        )
    if (
        params.size != 12
        or fixed.size != 3
        or not np.all(np.isfinite(params))
        or not np.all(np.isfinite(fixed))
    ):
        raise DataError(
            f"{path}: an ITK {kind} needs 12 parameters and 3 fixed parameters; found {params.size} and "
            f"{fixed.size} (is the file truncated?)"
        )
    A, t = params[:9].reshape(3, 3), params[9:]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = A, t + fixed - A @ fixed
    return T


def dumps_text(T_dst_src: np.ndarray) -> str:
    """ITK text-file contents for ``T_dst_src`` (see the module docstring for the matrix written)."""
    params, fixed = _parameters(to_file_matrix(T_dst_src))
    return (
        f"{HEADER}\n#Transform 0\nTransform: {_WRITE_TYPE}\n"
        f"Parameters: {' '.join(format_number(v) for v in params)}\n"
        f"FixedParameters: {' '.join(format_number(v) for v in fixed)}\n"
    )


def _numbers(value: str, path: Path, key: str) -> np.ndarray:
    try:
        return np.array([float(v) for v in value.split()], dtype=np.float64)
    except ValueError:
        raise DataError(
            f"{path}: ITK {key} holds a value that is not a number; is the file damaged?"
        ) from None


def loads_text(text: str, path: Path) -> np.ndarray:
    """``T_dst_src`` from the text of an ITK transform file holding exactly one linear transform."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines or not is_itk_text(lines[0]):
        raise DataError(
            f"{path} does not start with {HEADER!r}, so it is no ITK transform file; check --from"
        )
    if lines[0] != HEADER:
        raise DataError(
            f"{path} is {lines[0][1:]!r}; endolab reads {HEADER[1:]!r} (re-save it with ITK 4 or later)"
        )
    fields: dict[str, list[str]] = {}
    for ln in lines[1:]:
        if ln.startswith("#"):
            continue
        key, sep, value = ln.partition(":")
        if not sep:
            raise DataError(f"{path}: line {ln[:40]!r} is not 'Key: value'; is the file damaged?")
        fields.setdefault(key.strip(), []).append(value.strip())
    kinds = fields.get("Transform", [])
    if len(kinds) != 1 or len(fields.get("Parameters", [])) != 1:
        raise DataError(
            f"{path} holds {len(kinds)} transforms; endolab reads a file with exactly one linear transform "
            "(split a composite transform in Slicer first)"
        )
    params = _numbers(fields["Parameters"][0], path, "Parameters")
    fixed = _numbers((fields.get("FixedParameters") or ["0 0 0"])[0], path, "FixedParameters")
    return from_file_matrix(_matrix(kinds[0], params, fixed, path))


def _h5py():
    try:
        import h5py
    except ImportError:
        raise InputError("ITK .h5 transform files need h5py: pip install h5py (or use .tfm)") from None
    return h5py


def write_h5(path: Path, T_dst_src: np.ndarray) -> Path:
    """Write ``T_dst_src`` as an ITK HDF5 transform file, atomically (made in memory, then renamed)."""
    h5py = _h5py()
    params, fixed = _parameters(to_file_matrix(T_dst_src))
    buf = _bytes_io.BytesIO()
    with h5py.File(buf, "w") as f:
        string = h5py.string_dtype(encoding="ascii")  # ITK reads variable-length ASCII
        g = f.create_group("TransformGroup/0")
        g.create_dataset("TransformType", data=np.array([_WRITE_TYPE], dtype=object), dtype=string)
        g.create_dataset("TransformParameters", data=params)
        g.create_dataset("TransformFixedParameters", data=fixed)
    return write_bytes(path, buf.getvalue())


def read_h5(path: Path) -> np.ndarray:
    """``T_dst_src`` from an ITK HDF5 transform file holding one linear transform."""
    h5py = _h5py()
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DataError(f"{path} is not a readable HDF5 file ({exc}); is it truncated?") from None
    with f:
        group = f.get("TransformGroup")
        if group is None or "0" not in group:
            raise DataError(f"{path} has no /TransformGroup/0, so it is no ITK transform file; check --from")
        if len(group) != 1:
            raise DataError(f"{path} holds {len(group)} transforms; endolab reads a file with exactly one")
        g = group["0"]
        try:
            kind = g["TransformType"][0]
            params = np.asarray(g["TransformParameters"][()], dtype=np.float64).ravel()
            fixed = np.asarray(g["TransformFixedParameters"][()], dtype=np.float64).ravel()
        except KeyError as exc:
            raise DataError(f"{path}: /TransformGroup/0 lacks {exc}; is the file damaged?") from None
    kind = kind.decode() if isinstance(kind, bytes) else str(kind)
    return from_file_matrix(_matrix(kind, params, fixed, path))


def write_text_file(path: Path, T_dst_src: np.ndarray) -> Path:
    """Write an ITK text transform file (``.tfm`` or ``.txt``) atomically."""
    return write_text(path, dumps_text(T_dst_src))


def read_text_file(path: Path) -> np.ndarray:
    """``T_dst_src`` from an ITK text transform file."""
    return loads_text(read_text(path, "an ITK transform file"), path)
