"""Camera sensor noise: renders are flat-shaded, so without noise their JPEGs are several times
smaller than real camera frames, and byte-throughput measurements would flatter nobody.

Each camera gets one seeded noise field (fixed-pattern and shot noise alike, Gaussian with
sigma in 8-bit levels), shifted by a random offset every frame: the noise changes from frame to
frame at the cost of a roll, not of drawing millions of samples per image.
"""

from __future__ import annotations

import numpy as np
from PIL import Image


class SensorNoise:
    def __init__(self, sigma: float, rng: np.random.Generator) -> None:
        self.sigma = sigma
        self._rng = rng
        self._fields: dict[tuple[int, int], np.ndarray] = {}

    def apply(self, image: Image.Image) -> Image.Image:
        if self.sigma <= 0:
            return image
        pixels = np.asarray(image, dtype=np.int16)
        field = self._fields.get(pixels.shape[:2])
        if field is None:
            noise = self._rng.normal(0.0, self.sigma, pixels.shape)
            field = self._fields[pixels.shape[:2]] = noise.round().astype(np.int16)
        dy, dx = (int(v) for v in self._rng.integers(0, pixels.shape[:2]))
        shifted = np.roll(field, (dy, dx), axis=(0, 1))
        return Image.fromarray(np.clip(pixels + shifted, 0, 255).astype(np.uint8))
