"""Pictures: label palette, image grids, side-by-side comparisons (uint8 RGB arrays, written with OpenCV)."""

import io
import sys
from pathlib import Path

import cv2
import numpy as np

from bishtorch.provenance import write_bytes

# Label colours (RGB), none near white: white (all channels >= 250) is the background in the released code.
PALETTE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
    [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207], [0, 0, 128], [128, 0, 0],
    [0, 128, 0], [128, 128, 0], [0, 128, 128], [64, 0, 64],
], dtype=np.uint8)
BACKGROUND = np.array([255, 255, 255], dtype=np.uint8)
UNLABELLED = np.array([0, 0, 0], dtype=np.uint8)


def colorize_labels(labels: np.ndarray) -> np.ndarray:
    """``[..., H, W]`` label ids (-1 background, -2 unlabelled) -> ``[..., H, W, 3]`` uint8 RGB."""
    labels = np.asarray(labels)
    out = np.empty(labels.shape + (3,), dtype=np.uint8)
    out[...] = BACKGROUND
    fg = labels >= 0
    out[fg] = PALETTE[labels[fg] % len(PALETTE)]
    out[labels == -2] = UNLABELLED
    return out


def silhouette_image(mask: np.ndarray) -> np.ndarray:
    """``[..., H, W]`` bool -> ``[..., H, W, 3]`` uint8, black foreground on white (the released code's PNGs)."""
    out = np.full(np.shape(mask) + (3,), 255, dtype=np.uint8)
    out[np.asarray(mask, dtype=bool)] = 0
    return out


def image_grid(images: np.ndarray, ncols: int, pad: int = 2, pad_value: int = 200) -> np.ndarray:
    """Tile ``[n, H, W, 3]`` images into one ``[rows*(H+pad), ncols*(W+pad), 3]`` picture."""
    n, h, w = images.shape[:3]
    nrows = -(-n // ncols)
    out = np.full((nrows * (h + pad) + pad, ncols * (w + pad) + pad, 3), pad_value, dtype=np.uint8)
    for i in range(n):
        r, c = divmod(i, ncols)
        out[pad + r * (h + pad):pad + r * (h + pad) + h, pad + c * (w + pad):pad + c * (w + pad) + w] = images[i]
    return out


def put_title(image: np.ndarray, text: str, height: int = 28) -> np.ndarray:
    """Add a white band with ``text`` above an RGB image."""
    band = np.full((height, image.shape[1], 3), 255, dtype=np.uint8)
    cv2.putText(band, text, (6, height - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([band, image], axis=0)


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    return write_bytes(path, buf.tobytes())


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use: the core runs without it)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def figure_png(fig, dpi: int = 90, **savefig) -> bytes:
    """A matplotlib figure as PNG bytes; a pyplot figure is closed (its memory freed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **savefig)
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)
    return buf.getvalue()
