"""Shape sources: where the clouds of a dataset come from.

Every source has ``.shapes() -> list[Shape]``:

* :class:`SyntheticSource`: analytic shapes (:mod:`normalstitch.data.synthetic`) in every
  protocol category (:mod:`.generated`).
* :class:`MeshSource`: mesh files sampled area-weighted with face normals, then the protocol
  variants (how PCPNet built its benchmark; :mod:`.generated`).
* :class:`PCPNetSource`: the original benchmark files, read as published (:mod:`.pcpnet`).
* :class:`CombinedSource`: several sources as one (:mod:`.combined`).

What they share (the :class:`ShapeSource` protocol, seeding, argument checks, the shared
data folder) is in :mod:`.common`. Generated clouds are reproducible: each (shape,
category) draws from its own generator seeded by ``(seed, source, shape name, category)``,
so adding a shape or a category does not change the others. With ``cache_dir`` set they
are cached as ``.npz`` (:mod:`normalstitch.data.cache`). Configs name the classes by this
package (``_target_: normalstitch.data.sources.MeshSource``).
"""

from normalstitch.data.sources.combined import CombinedSource
from normalstitch.data.sources.common import ShapeSource, variant_rng
from normalstitch.data.sources.generated import (
    MESH_SUFFIXES,
    MeshSource,
    SyntheticSource,
    normalize_mesh,
)
from normalstitch.data.sources.pcpnet import PCPNetSource

__all__ = [
    "MESH_SUFFIXES",
    "CombinedSource",
    "MeshSource",
    "PCPNetSource",
    "ShapeSource",
    "SyntheticSource",
    "normalize_mesh",
    "variant_rng",
]
