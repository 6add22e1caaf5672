"""Write heightfields/bump_map.png: a small non-periodic grey-scale bump map.

A 160 x 128 window cut from a larger Gaussian surface (roughness 0.3,
correlation length 6 pixels), so that its edges do not meet, the way a
scanned or photographed bump map does not tile. Stored as 16-bit PNG,
black = lowest, white = highest; the scene file beside it
(heightfields/bump_map.toml) gives the pixel size and the height of full white.

    python scripts/make_sample_bump_map.py
"""

from pathlib import Path

import numpy as np
from skimage import io

from gonio import Heightfield

PIXEL = 1 / 128  # pixel size in the scene's length unit
OUT = Path(__file__).resolve().parent.parent / "heightfields" / "bump_map.png"


def main() -> None:
    big = Heightfield.gaussian(resolution=512, correlation_length=6 * PIXEL, alpha=0.3, size=512 * PIXEL, seed=11)
    window = big.height[100:228, 40:200]  # 128 rows (y) x 160 columns (x)
    lo, hi = window.min(), window.max()
    grey = np.round((window - lo) / (hi - lo) * 65535).astype(np.uint16)
    io.imsave(OUT, grey, check_contrast=False)
    print(
        f"wrote {OUT}: {grey.shape[1]} x {grey.shape[0]} pixels; height_scale = {hi - lo:.6g}, pixel_size = {PIXEL:g}"
    )


if __name__ == "__main__":
    main()
