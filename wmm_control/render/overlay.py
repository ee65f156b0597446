"""Text in a corner of a picture: lines rasterised by FreeType (matplotlib's ``ft2font``, the rasteriser of its
Agg backend) in DejaVu Sans Mono, blended white onto a dark translucent box. About 0.1 ms a line."""

from __future__ import annotations

import numpy as np

__all__ = ["TextOverlay"]


class TextOverlay:
    """Writes lines of text into the top-left corner of RGB pictures ``height`` pixels high (the font scales with
    it: 11 px at 240)."""

    def __init__(self, height: int) -> None:
        from matplotlib import font_manager
        from matplotlib.ft2font import FT2Font

        path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans Mono"), fallback_to_default=True)
        self._font = FT2Font(path)
        self.px = max(8, round(height / 22))  # font size [px]
        self.pad = max(2, self.px // 3)

    def _line(self, text: str) -> np.ndarray:
        """Coverage (0 … 1) of ``text``, (h, w)."""
        f = self._font
        f.set_size(self.px, 72)  # points at 72 dpi: pixels
        f.set_text(text)
        f.draw_glyphs_to_bitmap(antialiased=True)
        return np.asarray(f.get_image(), dtype=np.float32) / 255.0

    def draw(self, img: np.ndarray, lines: list[str]) -> np.ndarray:
        """``img`` ((H, W, 3) uint8) with ``lines`` written in its top-left corner (modified in place, returned)."""
        masks = [self._line(s) for s in lines]
        step = round(self.px * 1.3)
        H, W = img.shape[:2]
        box_h = min(H, self.pad * 2 + step * len(masks))
        box_w = min(W, self.pad * 2 + max((m.shape[1] for m in masks), default=0))
        box = img[:box_h, :box_w].astype(np.float32) * 0.45  # darken: the box
        for i, m in enumerate(masks):
            y, x = self.pad + i * step, self.pad
            h, w = min(m.shape[0], box_h - y), min(m.shape[1], box_w - x)
            if h <= 0 or w <= 0:
                continue
            a = m[:h, :w, None]
            box[y:y + h, x:x + w] = box[y:y + h, x:x + w] * (1 - a) + 255.0 * a
        img[:box_h, :box_w] = np.clip(box, 0, 255).astype(np.uint8)
        return img
