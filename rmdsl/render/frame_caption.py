"""A caption panel under a video frame: lines of coloured text, drawn with Pillow.

:func:`captioned` puts the panel *below* the frame, not over it, so the text
hides nothing of the scene, and pads the result with white to a multiple of
16 pixels each way: H.264 encoders work in 16-pixel blocks, and imageio would
otherwise rescale every frame (blurring the text) with a warning.

Pillow comes with the ``rl`` extra (imageio, which writes the videos, needs it
too). Its default font is used, at :data:`FONT_SIZE` points when Pillow has
FreeType, else its small built-in bitmap font.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from rmdsl.errors import RmdslError

__all__ = ["BLOCK", "FONT_SIZE", "INK", "Segment", "captioned", "panel_height"]

#: Frame sizes are padded to multiples of this many pixels.
BLOCK = 16
#: The caption's font size in pixels.
FONT_SIZE = 15
#: The default colour of text.
INK = (30, 30, 30)

_LINE = FONT_SIZE + 5  # pixels from one line to the next
_MARGIN = 6

#: One piece of a line: its text and RGB colour.
Segment = tuple[str, tuple[int, int, int]]


@lru_cache(maxsize=1)
def _font():
    try:
        from PIL import ImageFont
    except ImportError:
        raise RmdslError('video captions need Pillow: pip install "rmdsl[rl]"') from None
    try:
        return ImageFont.load_default(size=FONT_SIZE)
    except (TypeError, ImportError, OSError):  # an old Pillow, or one without FreeType
        return ImageFont.load_default()


def panel_height(lines: int) -> int:
    """The height in pixels of a panel of ``lines`` lines (before padding)."""
    return 2 * _MARGIN + lines * _LINE


def _padded(n: int) -> int:
    return -(-n // BLOCK) * BLOCK


def captioned(frame: np.ndarray, lines: Sequence[Sequence[Segment]]) -> np.ndarray:
    """``frame`` (``(H, W, 3)`` uint8) with a white panel of ``lines`` below it, padded to :data:`BLOCK`.

    Each line is a sequence of segments, drawn left to right; text wider
    than the frame is cut off at its right edge.
    """
    from PIL import Image, ImageDraw

    frame = np.asarray(frame, dtype=np.uint8)
    h, w = frame.shape[:2]
    out = np.full((_padded(h + panel_height(len(lines))), _padded(w), 3), 255, dtype=np.uint8)
    out[:h, :w] = frame[..., :3]
    image = Image.fromarray(out)
    draw = ImageDraw.Draw(image)
    font = _font()
    y = h + _MARGIN
    for line in lines:
        x = _MARGIN
        for text, rgb in line:
            draw.text((x, y), text, fill=tuple(rgb), font=font)
            x += draw.textlength(text, font=font)
        y += _LINE
    return np.asarray(image)
