"""What the formats with named fields (PLY, PCD, LAS) share when writing: the names they store
themselves, the columns a write adds, and float values bound for an integer field.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

#: The per-point fields every writer stores itself; attributes never carry them.
COORDINATE_AND_NORMAL_FIELDS = frozenset(
    {"x", "y", "z", "X", "Y", "Z", "nx", "ny", "nz", "normal_x", "normal_y", "normal_z"}
)


def retyped_fields(existing: dict[str, np.dtype], columns: dict[str, np.ndarray],
                   where: str) -> list[str]:
    """The names of ``columns`` whose existing field cannot hold their values: float
    values (normals, a confidence) bound for an integer field, which would store 0 or +-1.
    Writers give those fields the values' type instead, and say so (logged here).

    Args:
        existing: the file's field name -> dtype.
        columns: name -> values about to be written.
        where: the file, for the message.
    """
    retyped = [name for name, values in columns.items()
               if name in existing and np.dtype(existing[name]).kind != "f"
               and np.asarray(values).dtype.kind == "f"]
    if retyped:
        log.warning(
            "%s: fields %s were %s and are written as float32 now (their old integer values "
            "are replaced)", where, ", ".join(retyped),
            ", ".join(str(np.dtype(existing[n])) for n in retyped))
    return retyped


def field_columns(
    normals: np.ndarray | None,
    fields: dict[str, np.ndarray] | None,
    normal_names: tuple[str, str, str],
) -> dict[str, np.ndarray]:
    """The per-point columns a writer adds: normals under the format's names, then fields.

    Args:
        normals: (N, 3) or None, stored as float32 under ``normal_names``.
        fields: name -> (N,) values, or (N, C) split into ``name_0 .. name_{C-1}``.
        normal_names: the format's names, e.g. ``("nx", "ny", "nz")`` or PCL's
            ``("normal_x", "normal_y", "normal_z")``.

    Returns:
        name -> (N,) contiguous array, in that order.
    """
    columns: dict[str, np.ndarray] = {}
    if normals is not None:
        columns.update({name: np.ascontiguousarray(normals[:, i], dtype=np.float32)
                        for i, name in enumerate(normal_names)})
    for name, values in (fields or {}).items():
        values = np.asarray(values)
        if values.ndim == 1:
            columns[name] = values
        else:
            columns.update({f"{name}_{c}": values[:, c] for c in range(values.shape[1])})
    return columns
