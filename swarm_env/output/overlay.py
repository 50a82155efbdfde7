"""Text overlay of rendered frames: lines in a dark box, set from cached glyphs.

Drawing text through PIL's FreeType path costs milliseconds per frame; the overlay changes
every frame but its characters do not, so each character is rasterised once per size
(:func:`_glyph`) and lines are composed from those coverages with numpy.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from swarm_env.errors import InvalidValueError

__all__ = ["FONT_PX", "draw_overlay"]

#: Overlay text height, px, at 360 px image height (scaled with the image).
FONT_PX = 15
_OVERLAY_ALPHA = 0.6  # opacity of the dark box behind the overlay text
_OVERLAY_PAD_PX = 4


@functools.lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    # Pillow's built-in scalable font (FreeType); the bitmap font where FreeType is missing.
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ImportError, OSError):  # pragma: no cover - Pillow < 10.1
        return ImageFont.load_default()


def draw_overlay(
    image: NDArray[np.uint8],
    overlay: Mapping[str, str | float],
    scale: float = 1.0,
    caption: str | None = None,
) -> None:
    """Text lines in a semi-transparent dark box at the top-left corner, and an optional
    caption line at the bottom-left (in place)."""
    lines = []
    for key, value in overlay.items():
        if isinstance(value, str):
            text = value
        elif isinstance(value, (int, float, np.integer, np.floating)):
            text = f"{float(value):.4g}"
        else:
            raise InvalidValueError(f"overlay[{key!r}] must be a str or a number, got {value!r}")
        lines.append(f"{key} = {text}")
    pad = max(2, round(_OVERLAY_PAD_PX * scale))
    if lines:
        _text_box(image, lines, round(FONT_PX * scale), pad, pad, pad)
    if caption:
        size = round(0.8 * FONT_PX * scale)
        alpha = _text_alpha((caption,), size)
        _text_box(image, (caption,), size, pad, image.shape[0] - pad - alpha.shape[0], pad, alpha)


@functools.lru_cache(maxsize=4096)
def _glyph(char: str, size: int) -> tuple[NDArray[np.float32], int, int, float]:
    """A character's coverage (0-1), its offset from the pen position and its advance."""
    font = _font(size)
    left, top, right, bottom = font.getbbox(char)
    mask = Image.new("L", (max(1, right - left), max(1, bottom - top)), 0)
    ImageDraw.Draw(mask).text((-left, -top), char, fill=255, font=font)
    return np.asarray(mask, dtype=np.float32) / 255.0, int(left), int(top), font.getlength(char)


def _text_alpha(lines: Sequence[str], size: int) -> NDArray[np.float32]:
    """Coverage of ``lines`` set in the overlay font, (H, W), from cached glyphs."""
    ascent, descent = _font(size).getmetrics()
    step = ascent + descent + max(1, size // 5)
    width = max(sum(_glyph(c, size)[3] for c in line) for line in lines)
    alpha = np.zeros((step * len(lines) - size // 5, int(math.ceil(width)) + 2), np.float32)
    for row, line in enumerate(lines):
        x = 0.0
        for char in line:
            glyph, left, top, advance = _glyph(char, size)
            y0, x0 = row * step + top, int(round(x)) + left
            # a glyph may reach left of its pen position (left < 0): clip, never drop it
            sy, sx = max(0, -y0), max(0, -x0)
            h = min(glyph.shape[0], alpha.shape[0] - y0)
            w = min(glyph.shape[1], alpha.shape[1] - x0)
            if h > sy and w > sx:
                cell = alpha[y0 + sy : y0 + h, x0 + sx : x0 + w]
                np.maximum(cell, glyph[sy:h, sx:w], out=cell)
            x += advance
    return alpha


def _text_box(
    image: NDArray[np.uint8],
    lines: Sequence[str],
    size: int,
    x: int,
    y: int,
    pad: int,
    alpha: NDArray[np.float32] | None = None,
) -> None:
    """White text on a darkened box, blended into ``image`` in place."""
    if alpha is None:
        alpha = _text_alpha(lines, size)
    h, w = alpha.shape
    y0, x0 = max(0, y - pad), max(0, x - pad)
    y1, x1 = min(image.shape[0], y + h + pad), min(image.shape[1], x + w + pad)
    region = image[y0:y1, x0:x1].astype(np.float32)
    region *= 1.0 - _OVERLAY_ALPHA
    th, tw = min(h, y1 - y), min(w, x1 - x)
    if th > 0 and tw > 0:
        a = alpha[:th, :tw, None]
        sub = region[y - y0 : y - y0 + th, x - x0 : x - x0 + tw]
        sub += a * (255.0 - sub)
    image[y0:y1, x0:x1] = region.astype(np.uint8)
