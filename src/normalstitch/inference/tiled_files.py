"""The streaming files of a tiled run (:mod:`normalstitch.inference.tiled`): the input read
chunk by chunk (LAS/LAZ with laspy's chunk iterator, ``.npy`` by memory map), the
estimator's float32 frame, the run's temporary memory-mapped arrays, the first pass over
the input, and the output written in the input's order with every field kept."""

from __future__ import annotations

import copy
import dataclasses
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from normalstitch.inference.inputs import unit_frame
from normalstitch.io.cloud import recentring_offset
from normalstitch.io.errors import io_error
from normalstitch.utils.atomic import atomic_path

log = logging.getLogger(__name__)

__all__ = ["TILED_SUFFIXES", "Frame", "StreamSource", "WorkFiles", "read_pass", "write_output"]

#: Input suffix -> output suffixes a tiled run writes (the same family keeps every field).
TILED_SUFFIXES = {".las": (".las", ".laz"), ".laz": (".las", ".laz"), ".npy": (".npy", ".npz")}


class StreamSource:
    """An input file read in chunks: absolute float64 coordinates (and LAS records)."""

    def __init__(self, path: Path, chunk_size: int) -> None:
        self.path, self.chunk_size = path, int(chunk_size)
        self.suffix = path.suffix.lower()
        if not path.is_file():
            raise io_error(path, "file not found", "Check the path.")
        if self.suffix not in TILED_SUFFIXES:
            raise io_error(path, f"tiled estimation reads {', '.join(TILED_SUFFIXES)}, not "
                                 f"{self.suffix}", "Convert it, or estimate it whole "
                                 "(without max_points_in_memory).")
        if self.suffix == ".npy":
            self.array = np.load(path, mmap_mode="r", allow_pickle=False)
            if self.array.ndim != 2 or self.array.shape[1] not in (3, 6) \
                    or self.array.dtype.kind not in "iuf":
                raise io_error(path, f"array has shape {self.array.shape} and dtype "
                                     f"{self.array.dtype}", "Store (N, 3) or (N, 6) numbers.")
            self.num_points = int(self.array.shape[0])
        else:
            import laspy

            with laspy.open(str(path)) as reader:
                self.header = copy.deepcopy(reader.header)
                self.num_points = int(reader.header.point_count)
        if self.num_points == 0:
            raise io_error(path, "the file contains no points", "Give a non-empty file.")
        # LAS is always recentred (read_las); an array only when it is far from the origin
        self.recenter = self.suffix != ".npy"

    def records(self) -> Iterator[Any]:
        """LAS/LAZ point records, ``chunk_size`` at a time."""
        import laspy

        with laspy.open(str(self.path)) as reader:
            yield from reader.chunk_iterator(self.chunk_size)

    def xyz(self) -> Iterator[np.ndarray]:
        """(C, 3) float64 absolute coordinates, in file order."""
        if self.suffix == ".npy":
            for start in range(0, self.num_points, self.chunk_size):
                yield np.asarray(self.array[start:start + self.chunk_size, :3], np.float64)
            return
        for chunk in self.records():
            yield np.stack([np.asarray(chunk.x), np.asarray(chunk.y), np.asarray(chunk.z)], 1)

@dataclasses.dataclass
class Frame:
    """The estimator's float32 frame: ``f32((f64(f32(abs - centre)) - shift) / scale)``,
    which is what ``read_point_cloud`` then ``validate_cloud`` make of the whole cloud."""

    centre: np.ndarray
    shift: np.ndarray
    scale: float

    @classmethod
    def of_bounds(cls, lo: np.ndarray, hi: np.ndarray, recenter: bool) -> Frame:
        """From the finite rows' float64 bounds (rounding is monotone, so the bounds of the
        float32 points are the rounded bounds)."""
        centre = recentring_offset(lo, hi, True if recenter else None)
        lo32 = (lo - centre).astype(np.float32).astype(np.float64)
        hi32 = (hi - centre).astype(np.float32).astype(np.float64)
        shift, scale = unit_frame(lo32, hi32)  # what validate_cloud does with the float32 points
        return cls(centre, shift, scale)

    def points(self, absolute: np.ndarray) -> np.ndarray:
        """(C, 3) float64 absolute -> float32 estimator coordinates."""
        pts = (absolute - self.centre).astype(np.float32).astype(np.float64) - self.shift
        return (pts if self.scale == 1.0 else pts / self.scale).astype(np.float32)

    def absolute(self, points: np.ndarray) -> np.ndarray:
        """(C, 3) estimator coordinates -> float64 absolute (to float32 detail)."""
        return points.astype(np.float64) * self.scale + self.shift + self.centre

class WorkFiles:
    """The temporary arrays of one run, as raw files read back in slices: plain reads keep
    the pages out of this process's resident memory, where a long-lived memory map of a
    50M-point file would pile them up."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def create(self, name: str, dtype: Any, shape: tuple[int, ...], fill: float = 0) -> None:
        """A new array file (filled with ``fill``, in chunks)."""
        mm = np.lib.format.open_memmap(self.folder / f"{name}.npy", "w+", dtype, shape)
        if fill:
            for start in range(0, shape[0], 1 << 20):
                mm[start:start + (1 << 20)] = fill
        del mm

    def read(self, name: str) -> np.ndarray:
        """A whole array file, read into memory (no file pages left mapped)."""
        return np.load(self.folder / f"{name}.npy")

    def map(self, name: str, mode: str = "r") -> np.memmap:
        """A memory map of an array file, to be dropped after one chunk or tile."""
        return np.load(self.folder / f"{name}.npy", mmap_mode=mode)

def read_pass(source: StreamSource, files: WorkFiles) -> tuple[Frame, int, bool]:
    """Pass 1: absolute coordinates of the finite rows to ``abs`` (and which rows are
    finite to ``finite``), then pass 1b: their estimator frame to ``points``.

    Returns:
        The frame, the number of finite rows, whether all rows are.
    """
    n = source.num_points
    files.create("abs", np.float64, (n, 3))
    files.create("finite", np.bool_, (n,))
    lo, hi, count, row = np.full(3, np.inf), np.full(3, -np.inf), 0, 0
    for xyz in source.xyz():
        good = np.isfinite(xyz).all(axis=1)
        rows = xyz[good]
        out, fin = files.map("abs", "r+"), files.map("finite", "r+")
        out[count:count + rows.shape[0]] = rows
        fin[row:row + good.size] = good
        del out, fin  # unmapped after each chunk, so its pages leave this process
        row += good.size
        if rows.size:
            lo, hi = np.minimum(lo, rows.min(0)), np.maximum(hi, rows.max(0))
        count += rows.shape[0]
    if count == 0:
        raise io_error(source.path, "no point has finite coordinates", "Check the file.")
    frame = Frame.of_bounds(lo, hi, source.recenter)
    files.create("points", np.float32, (count, 3))
    for start in range(0, count, source.chunk_size):
        absolute = np.array(files.map("abs")[start:min(start + source.chunk_size, count)])
        out = files.map("points", "r+")
        out[start:start + absolute.shape[0]] = frame.points(absolute)
        del out
    return frame, count, count == n

def write_output(source: StreamSource, files: WorkFiles, dst: Path, with_confidence: bool,
           chunk: int) -> None:
    """The output, in the input's order, chunk by chunk, renamed into place at the end."""
    def per_chunk() -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
        row = finite_row = 0
        while row < source.num_points:
            stop = min(row + chunk, source.num_points)
            good = np.asarray(files.map("finite")[row:stop])
            pos = np.asarray(files.map("pos")[finite_row:finite_row + int(good.sum())])
            normals = np.full((stop - row, 3), np.nan, np.float32)
            normals[good] = files.map("normals")[pos]
            conf = None
            if with_confidence:
                conf = np.full(stop - row, np.nan, np.float32)
                conf[good] = files.map("confidence")[pos]
            yield normals, conf
            finite_row += int(good.sum())
            row = stop

    if source.suffix == ".npy":
        _write_npy(source, dst, per_chunk(), with_confidence)
    else:
        _write_las(source, dst, per_chunk(), with_confidence)

def _write_las(source: StreamSource, dst: Path, chunks: Iterator, with_confidence: bool) -> None:
    """The input's records with ``nx ny nz`` (and ``confidence``) extra dimensions, as
    :func:`~normalstitch.io.las.write_las_like` names and types them."""
    import laspy

    from normalstitch.io.fields import field_columns, retyped_fields
    from normalstitch.io.las import _NORMAL_DIMS, _clear_creation_date, _las_extra_type

    header = copy.deepcopy(source.header)
    probe = field_columns(np.zeros((1, 3), np.float32),
                          {"confidence": np.zeros(1, np.float32)} if with_confidence else None,
                          _NORMAL_DIMS)
    extra = set(header.point_format.extra_dimension_names)
    retyped = retyped_fields({name: header.point_format.dtype()[name] for name in extra},
                             probe, str(dst))
    if retyped:
        header.remove_extra_dims(retyped)
    have = set(header.point_format.dimension_names)
    new = [laspy.ExtraBytesParams(name=name, type=_las_extra_type(values.dtype))
           for name, values in probe.items() if name not in have]
    if new:
        header.add_extra_dims(new)
    copied = [name for name in source.header.point_format.dimension_names
              if name in set(header.point_format.dimension_names) and name not in probe]
    with atomic_path(dst) as tmp:
        with laspy.open(str(tmp), mode="w", header=header,
                        do_compress=dst.suffix.lower() == ".laz") as writer:
            for records, (normals, conf) in zip(source.records(), chunks):
                out = laspy.ScaleAwarePointRecord.zeros(len(records), header=header)
                for name in copied:  # raw integer X Y Z and every other field as read
                    out[name] = records[name]
                columns = field_columns(normals, {"confidence": conf} if with_confidence
                                        else None, _NORMAL_DIMS)
                for name, values in columns.items():
                    out[name] = values
                writer.write_points(out)
            evlrs = getattr(source.header, "evlrs", None)
            if evlrs:
                writer.write_evlrs(evlrs)
        if source.header.creation_date is None:
            _clear_creation_date(tmp)

def _write_npy(source: StreamSource, dst: Path, chunks: Iterator, with_confidence: bool) -> None:
    """``.npy`` (N, 6) (the input's float dtype when float32, else float64, so coordinates
    come back as read) or ``.npz`` ``points`` and ``normals`` (and ``confidence``)."""
    n = source.num_points
    dtype = np.float32 if source.array.dtype == np.float32 else np.float64
    with atomic_path(dst) as tmp:
        if dst.suffix.lower() == ".npy":
            out = np.lib.format.open_memmap(tmp, "w+", dtype, (n, 6))
            for start, (normals, _) in zip(range(0, n, source.chunk_size), chunks):
                stop = start + normals.shape[0]
                out[start:stop, :3] = source.array[start:stop, :3]
                out[start:stop, 3:] = normals
            out.flush()
            del out
            return
        # .npz: the normals into a plain .npy beside, then np.savez streams both arrays
        side = tmp.with_name(tmp.name + ".normals.npy")
        try:
            nm = np.lib.format.open_memmap(side, "w+", np.float32, (n, 4 if with_confidence else 3))
            for start, (normals, conf) in zip(range(0, n, source.chunk_size), chunks):
                stop = start + normals.shape[0]
                nm[start:stop, :3] = normals
                if with_confidence:
                    nm[start:stop, 3] = conf
            nm.flush()
            points = source.array[:, :3]
            arrays = {"points": points if points.dtype == dtype else np.asarray(points, dtype),
                      "normals": nm[:, :3]}
            if with_confidence:
                arrays["confidence"] = nm[:, 3]
            with open(tmp, "wb") as handle:
                np.savez(handle, **arrays)
            del nm, arrays
        finally:
            side.unlink(missing_ok=True)
