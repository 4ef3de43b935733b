"""normalstitch: point-cloud normal estimation by patch stitching (Zhou et al.)."""

from normalstitch.utils.config import register_resolvers

register_resolvers()

__version__ = "0.1.0"


def estimate_normals(*args, **kwargs):  # noqa: D103 - documented in normalstitch.inference
    from normalstitch.inference import estimate_normals as _estimate_normals

    return _estimate_normals(*args, **kwargs)


estimate_normals.__doc__ = "See :func:`normalstitch.inference.estimate_normals`."

__all__ = ["estimate_normals", "__version__"]
