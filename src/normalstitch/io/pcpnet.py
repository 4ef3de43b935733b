"""The PCPNet benchmark layout: NAME.xyz, NAME.normals, NAME.pidx, NAME.curv and list files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import PointCloud, to_float32_points
from normalstitch.io.errors import io_error
from normalstitch.io.text import read_text_matrix, write_text_matrix
from normalstitch.utils.checks import rows_of_three_problem


def read_pcpnet_shape(root: str | os.PathLike, name: str) -> PointCloud:
    """Reads one PCPNet shape and its optional side files.

    Args:
        root: the folder holding the shape files.
        name: shape name without suffix, e.g. ``"armadillo100k_noise_white_1.00e-01"``.

    Returns:
        The cloud with ``normals`` (``NAME.normals``), ``eval_idx`` (``NAME.pidx``, int64,
        0-based) and ``curvatures`` (``NAME.curv``, (N, 2)) when those files exist, else None.

    Raises:
        PointCloudError: a missing ``NAME.xyz``, a malformed file, row counts that disagree
            (the message gives both), or ``.pidx`` entries out of range.
    """
    root = Path(root)
    xyz = root / f"{name}.xyz"
    if not xyz.is_file():
        raise io_error(
            xyz,
            f"PCPNet shape {name!r} not found in {str(root)!r}",
            "Check the dataset folder and the shape name (no suffix).",
        )
    coordinates = read_text_matrix(xyz, (3,), what="points")
    points, offset = to_float32_points(coordinates)
    n = points.shape[0]

    def side(suffix: str, cols: int, dtype: type, what: str) -> np.ndarray | None:
        file = root / f"{name}{suffix}"
        if not file.is_file():
            return None
        table = read_text_matrix(file, (cols,), dtype=dtype, what=what)
        if suffix != ".pidx" and table.shape[0] != n:
            raise io_error(
                file,
                f"has {table.shape[0]} rows but {xyz.name} has {n} points",
                f"Give one row of {what} per point.",
            )
        return table

    normals = side(".normals", 3, np.float64, "normals")
    curv = side(".curv", 2, np.float64, "curvatures")
    pidx_table = side(".pidx", 1, np.int64, "indices")
    eval_idx = None
    if pidx_table is not None:
        eval_idx = pidx_table[:, 0]
        if eval_idx.min() < 0 or eval_idx.max() >= n:
            raise io_error(
                root / f"{name}.pidx",
                f"indices span [{eval_idx.min()}, {eval_idx.max()}] but "
                f"{xyz.name} has {n} points (valid: 0..{n - 1})",
                "Give 0-based indices into the .xyz file.",
            )
    return PointCloud(
        points=points,
        source=coordinates,
        normals=normals,
        path=str(xyz),
        curvatures=curv,
        eval_idx=eval_idx,
        offset=offset,
    )


def read_shape_list(path: str | os.PathLike) -> list[str]:
    """Reads a benchmark list file: one shape name a line; blank lines and CR/LF ignored.

    Raises:
        PointCloudError: missing file or a file with no names.
    """
    path = Path(path)
    if not path.is_file():
        raise io_error(path, "shape list not found", "Check the path.")
    names = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    names = [n for n in names if n]
    if not names:
        raise io_error(path, "the shape list is empty", "Give one shape name a line.")
    return names


def write_pcpnet_normals(path: str | os.PathLike, normals: np.ndarray) -> None:
    """Writes a PCPNet ``.normals`` file (three ``%.6f`` columns), atomically.

    Args:
        path: destination, conventionally ``NAME.normals``.
        normals: (N, 3) normals.
    """
    normals = np.asarray(normals)
    problem = rows_of_three_problem(normals, "normals", min_rows=1)
    if problem:
        raise io_error(
            path,
            problem,
            "Pass one normal per point.",
        )
    write_text_matrix(path, normals.astype(np.float64), fmt="%.6f")


def write_pcpnet_shape(
    root: str | os.PathLike, name: str, points: np.ndarray, normals: np.ndarray,
    eval_idx: np.ndarray | None = None,
) -> None:
    """Writes one shape in the PCPNet layout, each file atomically: ``NAME.xyz`` and
    ``NAME.normals`` (``%.6f``), and ``NAME.pidx`` (0-based indices) when given.

    What :func:`read_pcpnet_shape` reads back; e.g. to publish one's own clouds in the
    benchmark's layout, or to build a small benchmark-shaped folder.

    Args:
        root: the dataset folder (created when missing).
        name: the shape name without suffix (a category suffix such as
            ``_noise_white_1.00e-02`` sets its protocol category).
        points: (N, 3) coordinates.
        normals: (N, 3) normals.
        eval_idx: (E,) indices into ``points`` of the evaluated subset, or None.
    """
    root = Path(root)
    points = np.asarray(points)
    problem = rows_of_three_problem(points, "points", min_rows=1)
    if problem:
        raise io_error(root / f"{name}.xyz", problem, "Pass (N, 3) coordinates.")
    if np.asarray(normals).shape != points.shape:
        raise io_error(root / f"{name}.normals",
                       f"has shape {np.asarray(normals).shape} but points {points.shape}",
                       "Pass one normal per point.")
    root.mkdir(parents=True, exist_ok=True)
    write_text_matrix(root / f"{name}.xyz", points.astype(np.float64), fmt="%.6f")
    write_pcpnet_normals(root / f"{name}.normals", normals)
    if eval_idx is not None:
        idx = np.asarray(eval_idx, dtype=np.int64).reshape(-1, 1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(points)):
            raise io_error(root / f"{name}.pidx", f"indices outside 0..{len(points) - 1}",
                           "Give 0-based indices into the points.")
        write_text_matrix(root / f"{name}.pidx", idx, fmt="%d")
