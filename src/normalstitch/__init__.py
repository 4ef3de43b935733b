"""normalstitch: point-cloud normal estimation by patch stitching (Zhou et al.)."""

from normalstitch.utils.config import register_resolvers

register_resolvers()

__version__ = "0.1.0"


def estimate_normals(*args, **kwargs):  # noqa: D103 - documented in normalstitch.inference
    from normalstitch.inference import estimate_normals as _estimate_normals

    return _estimate_normals(*args, **kwargs)


estimate_normals.__doc__ = "See :func:`normalstitch.inference.estimate_normals`."

def __getattr__(name: str):
    """``normalstitch.NormalEstimator`` / ``load_model`` without importing torch up front."""
    if name in ("NormalEstimator", "load_model"):
        from normalstitch import inference

        return getattr(inference, name)
    raise AttributeError(f"module 'normalstitch' has no attribute {name!r}")


__all__ = ["NormalEstimator", "estimate_normals", "load_model", "__version__"]
