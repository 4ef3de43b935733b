"""normalstitch: point-cloud normal estimation by patch stitching (Zhou et al.).

The API in one import: :func:`estimate_normals`, :class:`NormalEstimator`,
:func:`load_model`, :func:`read_point_cloud`, :func:`write_point_cloud`, and
:func:`estimate_files` for many files at once and :func:`estimate_tiled` for files
larger than memory.
"""

import os as _os

# OpenMP threads that wait for each other spin by default; on a machine whose cores are
# busy with other work they then burn the cores they wait for (the demo took 51.8 s of
# wall time and 60 s of CPU beside one other CPU-bound process, 35.5 s and 31 s with a
# passive wait). Read by the OpenMP runtime when torch loads it: set before importing torch.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from normalstitch.utils.config import register_resolvers  # noqa: E402

register_resolvers()

from normalstitch.batch import estimate_files  # noqa: E402
from normalstitch.inference import (  # noqa: E402
    NormalEstimator,
    estimate_normals,
    estimate_tiled,
    load_model,
)
from normalstitch.io import read_point_cloud, write_point_cloud  # noqa: E402

__version__ = "0.1.0"

__all__ = ["NormalEstimator", "__version__", "estimate_files", "estimate_normals",
           "estimate_tiled", "load_model",
           "read_point_cloud", "write_point_cloud"]
