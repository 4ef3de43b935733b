"""Classical baselines (PCA, jets) with the network's predictor signature.

A baseline is named ``<method>_<scale>`` (``pca_small``, ``jet_large``) or
``<method>_k<count>`` (``jet_k18``), in configs (``callbacks.stitch_eval.baselines``, the
``baselines`` of ``conf/evaluate.yaml``, ``predict``'s ``method``) and code alike
(:func:`baseline_from_name`, :func:`baselines_from_names`). Every baseline has ``.name``,
``predict(points (N, 3), query_idx (Q,) | None) -> (Q, 3)`` float32 unit normals, and the
predictor signature it shares with the network, ``columns(points, query_idx)``
(:mod:`normalstitch.predictor`), so one evaluation path (:mod:`normalstitch.stitching.evaluation`)
scores baselines and networks alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from normalstitch.baselines._common import SCALES
from normalstitch.baselines.jet import JetNormals
from normalstitch.baselines.pca import PCANormals

METHODS = {"pca": PCANormals, "jet": JetNormals}

__all__ = [
    "METHODS",
    "SCALES",
    "baseline_normals",
    "JetNormals",
    "PCANormals",
    "baseline_from_name",
    "baselines_from_names",
    "make_baselines",
]


def make_baselines(
    methods: Sequence[str] = ("pca", "jet"),
    scales: Sequence[str | int] = ("small", "medium", "large"),
) -> list[PCANormals | JetNormals]:
    """One predictor per method and scale, e.g. ``pca_small`` ... ``jet_large`` (a sweep in
    code; configs list the names, :func:`baselines_from_names`).

    Args:
        methods: names in :data:`METHODS`.
        scales: names in :data:`SCALES` or neighbour counts.

    Returns:
        The predictors, method-major.
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown baseline methods {unknown}; choose from {list(METHODS)}")
    return [METHODS[m](s) for m in methods for s in scales]


def baseline_normals(name: str, points: np.ndarray) -> np.ndarray:
    """Normals of a whole cloud by the baseline ``name`` (:func:`baseline_from_name`), with
    NaN/inf rows kept in place as NaN normals (as the network path does).

    Args:
        name: e.g. ``"jet_k18"``, ``"pca_medium"``.
        points: (N, 3) coordinates, any float dtype.

    Returns:
        (N, 3) float32 unit normals (sign arbitrary), NaN on non-finite rows.
    """
    baseline = baseline_from_name(name)
    pts = np.asarray(points, dtype=np.float64)
    finite = np.isfinite(pts).all(axis=1)
    out = np.full(pts.shape, np.nan, dtype=np.float32)
    good = pts[finite]
    # centred: the fits are translation invariant, float64 keeps far-away clouds exact
    out[finite] = baseline.predict(good - good.mean(axis=0))
    return out


def baseline_from_name(name: str) -> PCANormals | JetNormals:
    """The predictor a name such as ``pca_medium`` or ``jet_k64`` stands for (what the
    predictors call themselves: ``<method>_<scale name>`` or ``<method>_k<count>``).

    Raises:
        ValueError: an unknown method or scale, naming the known ones.
    """
    method, sep, scale = str(name).partition("_")
    if not sep or method not in METHODS:
        raise ValueError(f"baseline {name!r}: expected <method>_<scale> with a method in "
                         f"{sorted(METHODS)} and a scale in {list(SCALES)} or a count")
    count = scale[1:] if scale.startswith("k") else scale
    k: str | int = int(count) if count.isdigit() else scale
    if isinstance(k, str) and k not in SCALES:
        raise ValueError(f"baseline {name!r}: unknown scale {scale!r}; known: {list(SCALES)}")
    return METHODS[method](k)


def baselines_from_names(names: Sequence[str] | None) -> list[PCANormals | JetNormals]:
    """The predictors of a config's list of baseline names, in order.

    Args:
        names: e.g. ``["pca_small", "jet_k18"]`` (each as :func:`baseline_from_name` takes
            it); None or empty: none.

    Raises:
        ValueError: a mapping (the former ``{methods: [...], scales: [...]}`` form) or a
            bare string instead of a list, an unknown name, or two names of one baseline
            (``pca_k18`` is ``pca_small``).
    """
    if names is None:
        return []
    if isinstance(names, Mapping):
        methods, scales = names.get("methods") or [], names.get("scales") or []
        spelt = ",".join(f"{m}_{s}" for m in methods for s in scales) or "pca_small,jet_small"
        raise ValueError(f"baselines must be a list of names, got the mapping {dict(names)}; "
                         f"write baselines=[{spelt}] (null or [] for none)")
    if isinstance(names, str):
        raise ValueError(f"baselines must be a list of names, got the string {names!r}; "
                         f"write baselines=[{names}]")
    out = [baseline_from_name(name) for name in names]
    seen: dict[str, str] = {}
    for name, baseline in zip(names, out):
        if baseline.name in seen:
            raise ValueError(f"baselines {seen[baseline.name]!r} and {name!r} are the same "
                             f"baseline ({baseline.name}); list it once")
        seen[baseline.name] = name
    return out
