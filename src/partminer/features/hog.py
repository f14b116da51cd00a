"""Histograms of oriented gradients (Dalal and Triggs 2005), vectorised over a batch of images.

The light-field descriptor of App. A describes each silhouette view by its HOG. This is the
classic variant that :func:`skimage.feature.hog` computes (scikit-image is not a dependency):

1. gradients by central differences ``[-1, 0, 1]`` along rows and columns, zero on the image
   border;
2. unsigned orientation ``atan2(g_row, g_col)`` in degrees modulo 180, hard-assigned to one of
   ``bins`` equal sectors (sector ``b`` is ``[b, b + 1) * 180 / bins``); the magnitude is summed per
   ``cell x cell`` pixel cell and divided by the cell's pixel count;
3. overlapping blocks of ``block x block`` cells (stride one cell), each normalised by L2-Hys:
   ``v / sqrt(|v|^2 + eps^2)``, clipped at 0.2, normalised again.

The descriptor of one image is the blocks in row-major order, each block's cells in row-major
order, each cell's ``bins`` values: ``(R/cell - block + 1)^2 * block^2 * bins`` numbers.
"""

from __future__ import annotations

import numpy as np

#: L2-Hys constants (as in scikit-image)
EPS = 1e-5
CLIP = 0.2


def hog_dim(resolution: int, cell: int = 8, block: int = 2, bins: int = 9) -> int:
    """Length of the HOG descriptor of one ``resolution x resolution`` image."""
    nc = resolution // cell
    nb = nc - block + 1
    if nb < 1:
        raise ValueError(
            f"HOG needs at least {block} cells of {cell} pixels per side, "
            f"but the image is {resolution} pixels wide"
        )
    return nb * nb * block * block * bins


def hog(images: np.ndarray, cell: int = 8, block: int = 2, bins: int = 9) -> np.ndarray:
    """HOG descriptors of a batch of square images.

    Parameters
    ----------
    images : (b, R, R) float or bool
        ``R`` must be a multiple of ``cell`` (only whole cells are used otherwise).
    cell : int
        Cell side in pixels.
    block : int
        Block side in cells.
    bins : int
        Orientation bins over 0-180 degrees.

    Returns
    -------
    (b, hog_dim(R, cell, block, bins)) float32
    """
    img = np.asarray(images, dtype=np.float32)
    if img.ndim != 3 or img.shape[1] != img.shape[2]:
        raise ValueError(f"hog expects a (b, R, R) stack of square images, got shape {img.shape}")
    b, R, _ = img.shape
    dim = hog_dim(R, cell, block, bins)
    nc = R // cell
    gr = np.zeros_like(img)
    gc = np.zeros_like(img)
    gr[:, 1:-1, :] = img[:, 2:, :] - img[:, :-2, :]
    gc[:, :, 1:-1] = img[:, :, 2:] - img[:, :, :-2]
    # only pixels with a gradient contribute (for silhouettes: the few near the outline)
    W = nc * cell  # pixels outside whole cells are dropped
    bi, ri, ci = np.nonzero((gr[:, :W, :W] != 0) | (gc[:, :W, :W] != 0))
    g_r, g_c = gr[bi, ri, ci].astype(np.float64), gc[bi, ri, ci].astype(np.float64)
    mag = np.hypot(g_r, g_c)
    ori = np.rad2deg(np.arctan2(g_r, g_c)) % 180.0
    sector = (ori // (180.0 / bins)).astype(np.int64) % bins  # 180.0 from rounding -> 0
    key = ((bi * nc + ri // cell) * nc + ci // cell) * bins + sector
    hist = np.bincount(key, weights=mag, minlength=b * nc * nc * bins)
    hist = (hist / (cell * cell)).reshape(b, nc, nc, bins)
    nb = nc - block + 1
    # blocks: (b, nb, nb, block, block, bins)
    blocks = np.empty((b, nb, nb, block, block, bins), dtype=np.float64)
    for i in range(block):  # block x block slices, not per pixel
        for j in range(block):
            blocks[:, :, :, i, j, :] = hist[:, i : i + nb, j : j + nb, :]
    flat = blocks.reshape(b, nb, nb, -1)
    flat = flat / np.sqrt((flat**2).sum(axis=-1, keepdims=True) + EPS**2)
    flat = np.minimum(flat, CLIP)
    flat = flat / np.sqrt((flat**2).sum(axis=-1, keepdims=True) + EPS**2)
    out = flat.reshape(b, dim).astype(np.float32)
    return out
