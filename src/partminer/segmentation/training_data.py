"""Face feature sets of the segmenter and the per-shape training-sample job (Sec. 5.1).

Kept apart from :mod:`partminer.segmentation.segmenter` (which imports torch) so that the
worker processes of :func:`partminer.parallel.map_shapes` that extract training features
import only numpy / scipy and the feature code.

:func:`training_sample` is the job: for one training shape, sample ``faces_per_shape`` faces
area-weighted among those with a known label below the root and compute their features, with
a generator seeded from ``(random_state, shape index)`` — so the training set is the same
whatever the number of workers and whatever order they finish in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..scene import Mesh


def basic_face_features(mesh: Mesh, config=None, face_index=None, rng=None) -> dict[str, np.ndarray]:
    """Stand-in features (point position in the normalised frame and normal): groups pp, pn.

    Same interface as :func:`partminer.features.face.face_features`; for tests and quick runs.
    """
    from ..geometry import apply_transform, normalization_matrix

    idx = np.arange(mesh.n_faces) if face_index is None else np.asarray(face_index, dtype=np.int64)
    c = apply_transform(mesh.face_centroids[idx], normalization_matrix(mesh.vertices))
    return {"pp": c.astype(np.float32), "pn": mesh.face_normals[idx].astype(np.float32)}


def _app_b_features(mesh, config=None, face_index=None, rng=None):
    from ..features.face import face_features

    return face_features(mesh, config=config, face_index=face_index, rng=rng)


#: feature sets by name (stored in model.json so that load() rebuilds the same pipeline)
FEATURE_SETS: dict[str, Callable] = {"app_b": _app_b_features, "basic": basic_face_features}


def feature_config(features: str, feature_config: dict | None):
    """The :class:`~partminer.features.face.FaceFeatureConfig` of a stored dict (or None)."""
    if features != "app_b" or not feature_config:
        return None
    from ..features.face import FaceFeatureConfig

    return FaceFeatureConfig.from_dict(feature_config) if hasattr(FaceFeatureConfig, "from_dict") \
        else FaceFeatureConfig(**feature_config)


def sample_training_faces(mesh: Mesh, b: np.ndarray, n: int, rng) -> np.ndarray:
    """Up to ``n`` faces with a known label below the root, area-weighted, no replacement.

    Returns
    -------
    (k,) int, sorted face indices.
    """
    eligible = np.flatnonzero(b != 0)
    if len(eligible) == 0:
        return eligible
    w = mesh.face_areas[eligible]
    if w.sum() <= 0:
        w = np.ones(len(eligible))
    k = min(n, int((w > 0).sum()))
    pick = rng.choice(len(eligible), size=k, replace=False, p=w / w.sum())
    return np.sort(eligible[pick])


def training_sample(features: str, feature_cfg: dict | None, faces_per_shape: int,
                    random_state: int, item) -> tuple[dict, np.ndarray, np.ndarray] | None:
    """Features and deepest known labels of one training shape's sampled faces.

    Parameters
    ----------
    features, feature_cfg
        The feature set name and its config dict (``HierarchicalSegmenter.features`` /
        ``feature_config``).
    faces_per_shape : int
    random_state : int
    item : (index, mesh, b)
        ``index`` of the shape in the training list (seeds the generator), its mesh and the
        deepest known label ``b (m,)`` of every face.

    Returns
    -------
    (X, b_sampled, faces) or None when no face has a known label below the root.
        ``X``: feature group -> ``(k, d)`` float32; ``faces``: the sampled face indices.
    """
    i, mesh, b = item
    rng = np.random.default_rng([int(random_state), 7, int(i)])
    fi = sample_training_faces(mesh, b, faces_per_shape, rng)
    if len(fi) == 0:
        return None
    fn = FEATURE_SETS[features]
    X = fn(mesh, feature_config(features, feature_cfg), face_index=fi, rng=rng)
    return X, np.asarray(b)[fi], fi
