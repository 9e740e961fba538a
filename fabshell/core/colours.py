"""The colour of each mold: the same in ``assembly.step`` and in the reports."""

from __future__ import annotations

import colorsys


def cluster_colours(k: int) -> list[tuple[float, float, float]]:
    """``k`` distinct RGB colours in 0..1 (golden-ratio steps in hue, alternating saturation
    and value so that neighbours in the list differ in more than hue)."""
    out = []
    for i in range(k):
        h = (i * 0.618033988749895) % 1.0
        out.append(
            colorsys.hsv_to_rgb(h, 0.55 + 0.35 * ((i // 7) % 2), 0.92 - 0.25 * ((i // 3) % 2))
        )
    return out
