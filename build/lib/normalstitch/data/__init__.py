"""Shape sources, the PCPNet protocol and (in :mod:`normalstitch.data.datamodule`) the
LightningDataModule. Only the light, torch-free parts are re-exported here."""

from normalstitch.data.shapes import CATEGORIES, CATEGORY_LABELS, Shape
from normalstitch.data.sources import CombinedSource, MeshSource, PCPNetSource, SyntheticSource

__all__ = [
    "CATEGORIES",
    "CATEGORY_LABELS",
    "CombinedSource",
    "MeshSource",
    "PCPNetSource",
    "Shape",
    "SyntheticSource",
]
